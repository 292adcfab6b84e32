"""Compiled kernels over the log-activity (numba).

They compute exactly what :func:`planner_core.landscape.reference_step` computes, one cell
at a time, and only where something can still change:

* :func:`jacobi` runs synchronous iterations of the model (the paper's real-time mode) over
  an active set: a cell is recomputed only when a neighbour changed in the last iteration.
* :func:`solve` reaches the fixed point without iterating the whole grid until the wave has
  crossed it. Phase 0 *invalidates* (sets to -inf) every cell whose support dropped, so a
  closed door or a moved goal is rebuilt rather than decayed geometrically. Phase 1 is one
  Gauss-Seidel pass in order of decreasing activity (a Dijkstra-like sweep with an indexed
  heap), which is exact except for feedback from lower-activity neighbours. Phase 2 repeats
  Gauss-Seidel passes over the cells whose neighbours still change, until every change is
  within ``tol``. All three run in the log domain (:func:`_phase1_log`,
  :func:`_refine_log`), or for the plain discrete model (whose weights do not fall
  too steeply, see ``LINEAR_SPAN``) in a linear form that needs no exp, held in pass
  order (:func:`_solve_lin`). The fixed point of eq. (1) is unique (the
  update is a contraction), so this is the same fixed point the reference iteration
  reaches.

Connections are a table of offsets (see :class:`planner_core.landscape.Connections`).
Both kernels take ``table`` (the plain 8-neighbour table) and ``pen`` (no soft margin) as
None where unused: numba compiles one version per argument type, without the branch that
is not taken, which measured ~1.5x faster per cell (see :func:`_equilibrium`).

Helpers are inlined one of two ways. ``forceinline=True`` (LLVM's alwaysinline): numba
types the helper once per signature and LLVM inlines the machine code; the log-domain
helpers and the Jacobi step are built so. They and every kernel that calls them are
``_nrt=False``, which keeps their array arguments free of reference counting; it is set
on each, as numba would let a helper inherit it from whichever caller compiles it first.
``inline="always"`` (numba's inliner): the helper's IR is copied and typed again at each
call site, which costs compile time, but the linear form's helpers ran 1-6% faster this
way than inlined by LLVM (docs/decisions/0001-numerics.md, sixteenth round).
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

NEG = -np.inf
OBSTACLE = 2
GOAL = 1
BAND = 3  # free, in a soft margin's band: see planner_core.landscape.Connections.build

# Workspace flag bits.
DONE = np.uint8(1)  # popped in phase 1 of this run
INORDER = np.uint8(2)  # listed in the Gauss-Seidel order
ACTIVE = np.uint8(4)  # to recompute in the next refinement pass / Jacobi iteration
QUEUED = np.uint8(8)  # in the phase-0 queue


@nb.njit(cache=True, inline="always")
def _offset(x, y, k, W, H, cdx, cdy):
    """Index of the cell at offset ``k`` of (x, y), or -1 outside the map."""
    nx = x + cdx[k]
    ny = y + cdy[k]
    if nx < 0 or ny < 0 or nx >= W or ny >= H:
        return -1
    return ny * W + nx


@nb.njit(cache=True, forceinline=True, _nrt=False)  # type: ignore[call-overload]
def _connected(x, y, k, W, H, kind, cdx, cdy, mptr, mdx, mdy):
    """Index of the cell that connection ``k`` joins (x, y) to, or -1 where the map ends
    or the connection is cut (see :class:`planner_core.landscape.Connections`)."""
    j = _offset(x, y, k, W, H, cdx, cdy)
    if j < 0:
        return -1
    # A diagonal step is cut only between two blocked cells, a longer connection by any
    # blocked or band cell.
    diagonal = abs(cdx[k]) == 1 and abs(cdy[k]) == 1
    blocked = 0
    for m in range(mptr[k], mptr[k + 1]):
        mx = x + mdx[m]
        my = y + mdy[m]
        if mx < 0 or my < 0 or mx >= W or my >= H:
            kd = OBSTACLE
        else:
            kd = kind[my * W + mx]
        if kd == OBSTACLE:
            if not diagonal:
                return -1
            blocked += 1
        elif kd == BAND and not diagonal:
            return -1
    return -1 if blocked == 2 else j


# exp(z) for z <= 0, inlined into the 8-neighbour sum: libm's exp is reached through three
# calls per term (numba_exp, exp, __exp_compat, as a profile shows), and this measured ~4%
# faster on the 1024² converge. Terms below e^-40 are under one ulp of a sum whose largest
# term is 1, so they are 0 here. Cody-Waite reduction to |r| <= ln2/2 (fdlibm's split of
# ln 2, exact in k * _LN2_HI), the Taylor series to r^13 (remainder < 1e-17), and 2^k from
# a table: within 1 ulp of math.exp (tests/planner_core/test_numerics.py). Inlined by LLVM,
# not numba: by numba, its series was typed again at each of its 16 call sites in every
# kernel and specialisation, and compiling every kernel took 336 s instead of 195.
_INV_LN2 = 1.0 / math.log(2.0)
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_EXP_TAYLOR = tuple(1.0 / math.factorial(n) for n in range(13, -1, -1))  # r^13 ... r^0
_POW2 = np.array([2.0**k for k in range(-58, 1)])


@nb.njit(cache=True, forceinline=True, _nrt=False)  # type: ignore[call-overload]
def _exp_neg(z):
    zc = z if z > -40.0 else -40.0
    k = math.floor(zc * _INV_LN2 + 0.5)
    r = (zc - k * _LN2_HI) - k * _LN2_LO
    p = 0.0
    for c in _EXP_TAYLOR:
        p = p * r + c
    return p * _POW2[int(k) + 58] if z > -40.0 else 0.0


@nb.njit(cache=True, forceinline=True, _nrt=False)  # type: ignore[call-overload]
def _lse_add(v, top, acc):
    if v == NEG:
        return top, acc
    if v <= top:
        return top, acc + math.exp(v - top)
    return v, acc * math.exp(top - v) + 1.0


@nb.njit(cache=True, inline="always")
def _links8(i, kind, W, H, cc):
    """The default 8 connections of cell ``i`` (straight before diagonal).

    Returns the neighbours' indices, clamped into the map, and whether each connection
    exists. Without short-circuit tests (``&`` rather than ``and``) so that the tests
    compile to selects.
    """
    x = i % W
    y = i // W
    up = y > 0
    down = y < H - 1
    left = x > 0
    right = x < W - 1
    jn = i - W if up else i
    js = i + W if down else i
    dw = -1 if left else 0
    de = 1 if right else 0
    n = up & (kind[jn] != OBSTACLE)
    s = down & (kind[js] != OBSTACLE)
    w = left & (kind[i + dw] != OBSTACLE)
    e = right & (kind[i + de] != OBSTACLE)
    # a diagonal is cut between two blocked orthogonal cells, unless corners may be cut
    nw = up & left & (kind[jn + dw] != OBSTACLE) & ((n | w) | cc)
    ne = up & right & (kind[jn + de] != OBSTACLE) & ((n | e) | cc)
    sw = down & left & (kind[js + dw] != OBSTACLE) & ((s | w) | cc)
    se = down & right & (kind[js + de] != OBSTACLE) & ((s | e) | cc)
    j = (jn, i + dw, i + de, js, jn + dw, jn + de, js + dw, js + de)
    return j, (n, w, e, s, nw, ne, sw, se)


@nb.njit(cache=True, forceinline=True, _nrt=False)  # type: ignore[call-overload]
def _terms8(i, L, kind, W, H, clw, cc):
    """The 8 lateral terms ``log w_ij + L_j`` of cell ``i`` (-inf for a missing
    connection), unrolled, with their maximum and the neighbours' indices."""
    j, ok = _links8(i, kind, W, H, cc)
    t0 = L[j[0]] + clw[0] if ok[0] else NEG
    t1 = L[j[1]] + clw[1] if ok[1] else NEG
    t2 = L[j[2]] + clw[2] if ok[2] else NEG
    t3 = L[j[3]] + clw[3] if ok[3] else NEG
    t4 = L[j[4]] + clw[4] if ok[4] else NEG
    t5 = L[j[5]] + clw[5] if ok[5] else NEG
    t6 = L[j[6]] + clw[6] if ok[6] else NEG
    t7 = L[j[7]] + clw[7] if ok[7] else NEG
    top = max(max(max(t0, t1), max(t2, t3)), max(max(t4, t5), max(t6, t7)))
    return j, (t0, t1, t2, t3, t4, t5, t6, t7), top


@nb.njit(cache=True, forceinline=True, _nrt=False)  # type: ignore[call-overload]
def _lateral8(i, L, kind, W, H, clw, cc):
    """The default 8-neighbour table, unrolled for speed; a missing connection adds exp(-inf)."""
    _, t, top = _terms8(i, L, kind, W, H, clw, cc)
    if top == NEG:
        return NEG
    acc = (
        _exp_neg(t[0] - top)
        + _exp_neg(t[1] - top)
        + _exp_neg(t[2] - top)
        + _exp_neg(t[3] - top)
        + _exp_neg(t[4] - top)
        + _exp_neg(t[5] - top)
        + _exp_neg(t[6] - top)
        + _exp_neg(t[7] - top)
    )
    return top + math.log(acc)


# Not inlined (forceinline=False, or it would inherit the flag from its inlined callers):
# kept out of the hot 8-neighbour path, where its loop costs ~2x per cell. No NRT, as
# the kernels that call it (see the module docstring).
@nb.njit(cache=True, forceinline=False, _nrt=False)  # type: ignore[call-overload]
def _lateral_table(i, L, kind, W, H, cdx, cdy, clw, mptr, mdx, mdy):
    """Any connection table: one pass of a streaming logsumexp."""
    x = i % W
    y = i // W
    top = NEG
    acc = 0.0
    for k in range(cdx.shape[0]):
        j = _connected(x, y, k, W, H, kind, cdx, cdy, mptr, mdx, mdy)
        if j >= 0:
            top, acc = _lse_add(L[j] + clw[k], top, acc)
    return NEG if top == NEG else top + math.log(acc)


@nb.njit(cache=True, forceinline=True, _nrt=False)  # type: ignore[call-overload]
def _with_target(s, k, consts):
    """Add the target's input E to the lateral input ``s`` (log domain) if ``k`` is GOAL."""
    if k != GOAL:
        return s
    le = consts[2]
    if s == NEG:
        return le
    if s > le:
        return s + math.log1p(math.exp(le - s))
    return le + math.log1p(math.exp(s - le))


@nb.njit(cache=True, forceinline=True, _nrt=False)  # type: ignore[call-overload]
def _excitation(i, k, L, kind, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts):
    """log of the lateral input sum_j w_ij [x_j]+, plus E at the target (``k`` = kind)."""
    if consts[8] >= 0.0:
        s = _lateral8(i, L, kind, W, H, clw, consts[8] > 0.0)
    else:
        s = _lateral_table(i, L, kind, W, H, cdx, cdy, clw, mptr, mdx, mdy)
    return _with_target(s, k, consts)


@nb.njit(cache=True, forceinline=True, _nrt=False)  # type: ignore[call-overload]
def _output(e, i, k, pen, consts):
    """The cell's value for the excitation ``e``: eq. (4), or B e / (A + e) (shunting)."""
    if e == NEG:
        return NEG
    if consts[0] == 0.0:
        v = 0.0 if e >= 0.0 else consts[1] + e
    else:
        v = consts[4] + e - math.log(consts[5] + math.exp(e))
    if pen is not None and k != GOAL:
        v -= pen[i]
    return v


# Not inlined, as _lateral_table.
@nb.njit(cache=True, forceinline=False, _nrt=False)  # type: ignore[call-overload]
def _equilibrium_table(i, L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts):
    k = kind[i]
    if k == OBSTACLE:
        return NEG
    s = _lateral_table(i, L, kind, W, H, cdx, cdy, clw, mptr, mdx, mdy)
    return _output(_with_target(s, k, consts), i, k, pen, consts)


@nb.njit(cache=True, forceinline=True, _nrt=False)  # type: ignore[call-overload]
def _equilibrium(i, L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts, table):
    """The cell's value given its neighbours: eq. (1)-(4), or B e / (A + e) (shunting).

    ``table`` is None for the plain 8-neighbour table (unrolled in _lateral8) and the offsets
    ``cdx`` otherwise. Numba compiles the kernels once per type of this argument and drops
    the untaken branch: compiled with both branches, the 8-neighbour path ran ~1.5x slower
    per cell (measured).
    """
    if table is not None:
        return _equilibrium_table(i, L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts)
    k = kind[i]
    if k == OBSTACLE:
        return NEG
    s = _lateral8(i, L, kind, W, H, clw, consts[8] > 0.0)
    return _output(_with_target(s, k, consts), i, k, pen, consts)


@nb.njit(cache=True, forceinline=True, _nrt=False)  # type: ignore[call-overload]
def _step_value(i, L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts, table):
    """One iteration of the model for one cell (the reference step, cell-wise)."""
    if consts[0] == 0.0:
        return _equilibrium(i, L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts, table)
    k = kind[i]
    if k == OBSTACLE:
        return NEG
    e = _excitation(i, k, L, kind, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts)
    if e == NEG:
        return L[i] - consts[5] * consts[7]
    rate = consts[5] + math.exp(e)
    decay = -rate * consts[7]
    log_eq = consts[4] + e - math.log(rate)
    if pen is not None and k != GOAL:
        log_eq -= pen[i]
    b = log_eq + math.log(-math.expm1(decay))
    a = L[i] + decay
    if a == NEG:
        return b
    if a > b:
        return a + math.log1p(math.exp(b - a))
    return b + math.log1p(math.exp(a - b))


@nb.njit(cache=True, forceinline=True, _nrt=False)  # type: ignore[call-overload]
def _shunting_ahead(i, L, kind, pen, W, H, clw, consts):
    """The shunting model's value for cell ``i`` in a refinement pass, 8-neighbour table,
    with its lower neighbours predicted (the shunting counterpart of :func:`_ahead`).

    The shunting model's activity falls only by a factor of a few per cell, so the
    neighbours below a cell, which a pass in decreasing order reaches after it, feed back
    a large share of its input; a plain Gauss-Seidel pass leaves that share a pass behind,
    and the passes grew with the path (213 on a 512² random map). Predicting the lower
    neighbours' input as ``c x`` with ``c = s_below / x_old`` turns
    ``x = B' (s_above + s_below) / (A + s_above + s_below)`` (``B' = B e^-pen``) into
    ``c x^2 + (A + s_above - B' c) x - B' s_above = 0``, whose positive root is
    ``2 B' s_above / (p + sqrt(p^2 + 4 c B' s_above))`` with ``p = A + s_above - B' c``:
    no cancellation, and far from the goal, where ``s_above`` underflows, it reads
    ``B' s_above / p``. The fixed point satisfies it equally. The same guards as
    :func:`_ahead`: only while the loop gain ``B' c / (A + s_above)`` is below a half, and
    only for a rising cell or one fed mostly from above.
    """
    k = kind[i]
    if k == OBSTACLE:
        return NEG, 0.0
    li = L[i]
    j, t, top = _terms8(i, L, kind, W, H, clw, consts[8] > 0.0)
    if top == NEG:
        return NEG, 0.0
    # Split by the neighbour's value (a missing connection adds 0 to either side).
    e0 = _exp_neg(t[0] - top)
    e1 = _exp_neg(t[1] - top)
    e2 = _exp_neg(t[2] - top)
    e3 = _exp_neg(t[3] - top)
    e4 = _exp_neg(t[4] - top)
    e5 = _exp_neg(t[5] - top)
    e6 = _exp_neg(t[6] - top)
    e7 = _exp_neg(t[7] - top)
    below = (
        e0 * (L[j[0]] < li)
        + e1 * (L[j[1]] < li)
        + e2 * (L[j[2]] < li)
        + e3 * (L[j[3]] < li)
        + e4 * (L[j[4]] < li)
        + e5 * (L[j[5]] < li)
        + e6 * (L[j[6]] < li)
        + e7 * (L[j[7]] < li)
    )
    above = (e0 + e1 + e2 + e3 + e4 + e5 + e6 + e7) - below
    return _shunting_predict(i, k, li, top, above, below, pen, consts)


@nb.njit(cache=True, forceinline=True, _nrt=False)  # type: ignore[call-overload]
def _shunting_predict(i, k, li, top, above, below, pen, consts):
    """:func:`_shunting_ahead` from the lateral input split at the cell's old value
    ``li``: ``top + log(above)`` from neighbours at or above it, ``top + log(below)``.
    Returns ``(v, gain)``, ``gain`` the loop gain of the prediction (0 without one): a
    neighbour below that does not follow leaves ``v`` off by up to ``gain * |v - li|``."""
    if k != GOAL and li > NEG and above > 0.0 and below > 0.0:
        c = below * math.exp(top - li)
        bp = consts[4] - (pen[i] if pen is not None else 0.0)
        b = math.exp(bp)
        a = consts[5]
        sa = above * math.exp(top)  # 0 far from the goal, where only p matters
        if b * c < 0.5 * (a + sa):
            p = a + sa - b * c
            v = top + bp + math.log(2.0 * above / (p + math.sqrt(p * p + 4.0 * c * b * sa)))
            # The map x -> B' (s_above + c x) / (A + s_above + c x) is increasing and a
            # contraction here, so its fixed point v lies above li exactly when the plain
            # update does: a rising cell is one whose prediction rises.
            if v >= li or below <= above:
                return v, b * c / (a + sa)
    return _output(_with_target(top + math.log(above + below), k, consts), i, k, pen, consts), 0.0


@nb.njit(cache=True, forceinline=False, _nrt=False)  # type: ignore[call-overload]
def _shunting_ahead_table(i, L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts):
    """:func:`_shunting_ahead` for any connection table (not inlined, as
    :func:`_lateral_table`)."""
    k = kind[i]
    if k == OBSTACLE:
        return NEG, 0.0
    li = L[i]
    x = i % W
    y = i // W
    ta, above, tb, below = NEG, 0.0, NEG, 0.0
    for q in range(cdx.shape[0]):
        j = _connected(x, y, q, W, H, kind, cdx, cdy, mptr, mdx, mdy)
        if j >= 0:
            if L[j] < li:
                tb, below = _lse_add(L[j] + clw[q], tb, below)
            else:
                ta, above = _lse_add(L[j] + clw[q], ta, above)
    top = max(ta, tb)
    if top == NEG:
        return NEG, 0.0
    # both partial sums relative to the larger top
    above = above * math.exp(ta - top) if ta > NEG else 0.0
    below = below * math.exp(tb - top) if tb > NEG else 0.0
    return _shunting_predict(i, k, li, top, above, below, pen, consts)


# A change of a few ulps of L is rounding, not a change: under a tolerance below it the
# shunting model's passes went on for ever (tolerance 1e-15 on a 40² map: the pass cap).
_ROUNDING = 4 * 2.0**-52


@nb.njit(cache=True, forceinline=True, _nrt=False)  # type: ignore[call-overload]
def _significant(old, new, tol):
    if old == new:
        return False
    if old == NEG or new == NEG:
        return True
    return abs(new - old) > max(tol, _ROUNDING * abs(old))


# -- Jacobi iterations ---------------------------------------------------------------------


# nogil: the service converges in worker threads; other requests must keep running.
# No NRT: the helpers it calls are separate functions that LLVM inlines, and with the NRT
# each call with array arguments kept a reference count increment and decrement.
@nb.njit(cache=True, nogil=True, _nrt=False)  # type: ignore[call-overload]
def jacobi(
    L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts, active, k, tol, flags, table,
    cur, nxt, buf,
):  # fmt: skip
    """Run up to ``k`` synchronous iterations from the active cells.

    ``cur`` and ``nxt`` (int32) and ``buf`` (float64) are scratch with room for every cell.
    Returns ``(iterations, m, frontier)``: the cells still active are ``cur[:m]``, none
    when the landscape is stationary (no cell changed by more than ``tol`` and none was
    newly reached). ``frontier`` counts the cells the last iteration newly reached that
    connect to a cell not reached yet: when there are none, no later iteration reaches a
    new cell until an input changes. ``flags`` is scratch, all zero on entry and on exit.
    ``table``: see _equilibrium.
    """
    K = cdx.shape[0]
    a = cur
    b = nxt
    n = active.shape[0]
    for t in range(n):
        a[t] = active[t]
    it = 0
    frontier = 0
    while it < k and n > 0:
        reached = 0
        for t in range(n):
            buf[t] = _step_value(
                np.int64(a[t]), L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts,
                table,
            )  # fmt: skip
        m = 0
        for t in range(n):
            i = np.int64(a[t])
            new = buf[t]
            if _significant(L[i], new, tol):
                if L[i] == NEG:
                    reached += 1
                    buf[t] = np.nan  # marks the cell for the frontier count below
                x = i % W
                y = i // W
                if flags[i] & ACTIVE == 0:
                    flags[i] |= ACTIVE
                    b[m] = i
                    m += 1
                for kk in range(K):
                    j = _offset(x, y, kk, W, H, cdx, cdy)
                    if j >= 0 and flags[j] & ACTIVE == 0:
                        flags[j] |= ACTIVE
                        b[m] = j
                        m += 1
            L[i] = new
        frontier = 0
        if reached:
            for t in range(n):
                if buf[t] == buf[t]:
                    continue
                i = np.int64(a[t])
                x = i % W
                y = i // W
                for kk in range(K):
                    j = _connected(x, y, kk, W, H, kind, cdx, cdy, mptr, mdx, mdy)
                    if j >= 0 and kind[j] != OBSTACLE and L[j] == NEG:
                        frontier += 1
                        break
        for t in range(m):
            flags[b[t]] = 0
        a, b = b, a
        n = m
        it += 1
    if it % 2 == 1:  # the cells left are in nxt
        for t in range(n):
            cur[t] = nxt[t]
    return it, n, frontier


def _prefetch_typer(typingctx, a, i):
    """``_prefetch(a, i)`` in a kernel: start loading the cache line of ``a[i]`` (row i of
    a 2-D ``a``) ahead of its use.

    The passes read rows in an order known a few cells in advance, but each cell's update
    is long enough that the CPU does not reach the next cell's loads on its own: its
    misses would otherwise be paid one after another.
    """

    def codegen(context, builder, sig, args):
        aryty = sig.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        row = context.cast(builder, args[1], sig.args[1], types.intp)
        idx = [row] + [context.get_constant(types.intp, 0)] * (aryty.ndim - 1)
        ptr = cgutils.get_item_pointer(context, builder, aryty, ary, idx, wraparound=False)
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32])
        # named for the pointer type as this llvmlite spells it (typed or opaque)
        fn = builder.module.declare_intrinsic("llvm.prefetch", [i8p], fnty)
        # read, high temporal locality, data cache
        builder.call(fn, [builder.bitcast(ptr, i8p), i32(0), i32(3), i32(1)])
        return context.get_dummy_value()

    return types.void(a, i), codegen


# Any: the kernels call it with (a, i), which mypy cannot tell from the typer's signature.
_prefetch: Any = intrinsic(_prefetch_typer)


# -- indexed max-heap, 4-ary: half the levels of a binary heap; phase 1 measured ~20% faster


@nb.njit(cache=True, inline="always")
def _sift_up(hkey, hid, pos, j):
    key = hkey[j]
    c = hid[j]
    while j > 0:
        p = (j - 1) >> 2
        if hkey[p] >= key:
            break
        hkey[j] = hkey[p]
        hid[j] = hid[p]
        pos[hid[j]] = j
        j = p
    hkey[j] = key
    hid[j] = c
    pos[c] = j


@nb.njit(cache=True, inline="always")
def _push(hkey, hid, pos, n, key, c):
    """Insert ``c`` or raise its key; returns the new heap size."""
    j = pos[c]
    if j >= 0:
        if key > hkey[j]:
            hkey[j] = key
            _sift_up(hkey, hid, pos, j)
        return n
    hkey[n] = key
    hid[n] = c
    _sift_up(hkey, hid, pos, n)
    return n + 1


_U1 = np.uint64(1)
_U4 = np.uint64(4)


@nb.njit(cache=True, inline="always")
def _pop(hkey, hid, pos, n):
    c = hid[0]
    pos[c] = -1
    n -= 1
    if n > 0:
        key = hkey[n]
        last = hid[n]
        # Unsigned indices: numba adds a negative-index wraparound to every signed one.
        un = np.uint64(n)
        j = np.uint64(0)
        while True:
            lc = _U4 * j + _U1
            if lc >= un:
                break
            # the largest of up to four children
            b = lc
            bk = hkey[lc]
            end = min(lc + _U4, un)
            q = lc + _U1
            while q < end:
                if hkey[q] > bk:
                    b = q
                    bk = hkey[q]
                q += _U1
            if bk <= key:
                break
            hkey[j] = bk
            h = hid[b]
            hid[j] = h
            pos[h] = j
            j = b
        hkey[j] = key
        hid[j] = last
        pos[last] = j
    return c, n


@nb.njit(cache=True, forceinline=True, _nrt=False)  # type: ignore[call-overload]
def _gain(old, v, consts, log_tol):
    """How far a change of a cell from ``old`` to ``v`` reaches, for :func:`_moves`.

    In the discrete model a neighbour j's activity is ``beta * sum w x`` (times its soft
    attenuation), so the cell's share of it is ``beta * w * x_i / x_j`` and j moves by at
    most share * |dL_i| (log units), or by the share itself when the cell is newly reached.
    Upstream neighbours hold shares ~(beta w)^2 ~ 2.5e-7: most feedback can be left out.
    In the shunting model ``x_j = B S_j / (A + S_j)`` gives ``S_j >= A x_j / B``, so the
    share is at most ``(B / A) * w * x_i / x_j``, and ``d log x_j = A / (A + S_j) d log S_j``
    is at most the share of the change: ``B / A`` stands in for ``beta`` (on a 512² map,
    6% fewer updates than recomputing every neighbour).
    Returns ``log(beta * |change|) - log(tol)`` with the cell's activity factored in.
    """
    scale = consts[1] if consts[0] == 0.0 else consts[4] - consts[3]
    if old == NEG:
        return v + scale - log_tol
    return max(v, old) + math.log(abs(v - old)) + scale - log_tol


@nb.njit(cache=True, forceinline=True, _nrt=False)  # type: ignore[call-overload]
def _moves(gain, lj, pj, k, clw):
    """Can the change summarised by ``gain`` move neighbour j by more than the tolerance?"""
    if lj == NEG or lj + pj >= 0.0:
        return True  # newly reached or saturated: recompute
    return gain + clw[k] - pj - lj > 0.0


# -- phases 1 and 2 in the linear form -----------------------------------------------------
#
# Between obstacles and saturation the discrete model is linear: x_i = beta sum_j w_ij x_j.
# Phases 1 and 2 of the plain 8-neighbour discrete model therefore hold each cell they touch as
# x = m * 2**(512 k) with m in [1, 2**512) and an integer k, which cannot underflow either:
# an update is 8 multiply-adds instead of 8 exp and a log. Connected cells lie within a
# factor 1/(beta w) ~ 4e4 of each other, so their k differ by at most 1, and a term two or
# more blocks below the largest is below 2**-500 of it. Measured on the 1024² converge:
# refinement 0.80-1.02 s in the log domain, 0.52-0.53 s here (same updates); the ordered
# pass 356 ms in the log domain, 318 ms here (both before the cells were held by position,
# below).

_LIN_LOG = 512.0 * math.log(2.0)
# The largest -log(beta * w) of a connection for which that holds (less a margin for
# rounding); with a steeper fall (gamma > ~345 with beta = 0.01) a cell lit only through
# a diagonal would sit two blocks down and be dropped, so the log domain runs instead.
LINEAR_SPAN = _LIN_LOG - 1.0
_LIN_UP = 2.0**512
_LIN_DOWN = 2.0**-512
ZERO_K = -(2**30)  # k of x = 0 (m = 0)
# 2**(512 d) for d = clip(k_i - k_j, -2, 2): the factor from block k_j to block k_i
_LIN_F = np.array([0.0, _LIN_DOWN, 1.0, _LIN_UP, np.inf])


@nb.njit(cache=True, inline="always")
def _to_lin(v):
    """Log-activity to (m, k)."""
    if v == NEG:
        return 0.0, ZERO_K
    k = math.floor(v / _LIN_LOG)
    m = math.exp(v - k * _LIN_LOG)
    if m < 1.0:  # rounding at a block edge
        return m * _LIN_UP, int(k) - 1
    if m >= _LIN_UP:
        return m * _LIN_DOWN, int(k) + 1
    return m, int(k)


@nb.njit(cache=True, inline="always")
def _to_log(m, k):
    return NEG if m == 0.0 else math.log(m) + k * _LIN_LOG


_LN2 = math.log(2.0)


@nb.njit(cache=True, inline="always")
def _key_lin(m, k):
    """A heap key for (m, k), m > 0: its log-activity to within 0.06 below, without a log
    call (log2 taken linear between powers of two). Keys only order the ordered pass, and
    nearly equal cells swapped are what the rise added into popped cells
    (:func:`_add_lin`) and phase 2 correct anyway. Measured on the 1024² converge: 0.977
    of the time with math.log (21 alternated pairs), and 0.4% fewer updates."""
    f, e = math.frexp(m)  # m = f * 2**e, f in [0.5, 1)
    return (e - 2.0 + 2.0 * f) * _LN2 + k * _LIN_LOG


@nb.njit(cache=True, inline="always")
def _same_block(k, kmax):
    """The factor that brings a term of block ``k`` into block ``kmax`` >= k."""
    return 1.0 if k == kmax else (_LIN_DOWN if k == kmax - 1 else 0.0)


@nb.njit(cache=True, inline="always")
def _moves_lin(a, ka, mj, kj):
    """Can the change summarised by ``a`` (in block ``ka``, see :func:`_change_lin`) move a
    neighbour (mj, kj) by more than the tolerance, or is it unreached or saturated?"""
    f = _LIN_F[min(max(ka - kj, -2), 2) + 2]
    return (kj == 0) | (a * f > mj)


@nb.njit(cache=True, inline="always")
def _block_sum(m, k, lw):
    """Lateral inputs w_q x_q of 8 neighbours given as (m, k) tuples, in the block ``kmax``
    of the largest (0 where k is ZERO_K): ``(u, kmax)``."""
    kmax = max(max(max(k[0], k[1]), max(k[2], k[3])), max(max(k[4], k[5]), max(k[6], k[7])))
    u = (
        lw[0] * m[0] * _same_block(k[0], kmax),
        lw[1] * m[1] * _same_block(k[1], kmax),
        lw[2] * m[2] * _same_block(k[2], kmax),
        lw[3] * m[3] * _same_block(k[3], kmax),
        lw[4] * m[4] * _same_block(k[4], kmax),
        lw[5] * m[5] * _same_block(k[5], kmax),
        lw[6] * m[6] * _same_block(k[6], kmax),
        lw[7] * m[7] * _same_block(k[7], kmax),
    )
    return u, kmax


@nb.njit(cache=True, inline="always")
def _output_lin(i, kd, s, kmax, consts, beta):
    """(m, k) of a cell of kind ``kd`` whose lateral input is ``s`` in block ``kmax``."""
    if kd == GOAL or kmax == ZERO_K:
        # the target's input, or no lit neighbour: rare, so through the log domain
        e = NEG if kmax == ZERO_K else math.log(s) + kmax * _LIN_LOG
        return _to_lin(_output(_with_target(e, kd, consts), i, kd, None, consts))
    if kmax >= -1 and s >= (1.0 if kmax == 0 else _LIN_UP):
        return 1.0, 0  # the excitation reaches 1: g saturates (eq. (4))
    # s < 8 * w * 2**512, so beta * s stays below 2**512; beta * s >= beta * w_diag
    m_new = beta * s
    if m_new < 1.0:
        return m_new * _LIN_UP, kmax - 1
    return m_new, kmax


@nb.njit(cache=True, inline="always")
def _ahead(u, s, kmax, m_old, k_old, lw, beta):
    """The lateral input ``s`` of a cell in a refinement pass, with its lower neighbours
    predicted (``u``, ``kmax`` from :func:`_block_sum`; the cell held ``(m_old, k_old)``).

    The pass runs in order of decreasing activity, so the neighbours below this cell come
    later and still hold last pass's values; they follow this cell and mostly inherit its
    relative change. Predicting them as x_j * x_new / x_old turns
    x_new = beta (s_above + s_below) into x_new = beta s_above / (1 - beta s_below / x_old),
    which the fixed point satisfies equally, and removes most of the feedback error that
    a plain Gauss-Seidel pass leaves (measured on the 1024² converge when it came in:
    3 full passes instead of 4-5).

    Returns ``(s, share)``: ``share`` is what the neighbours below feed back, as a share
    of the cell (0 when nothing was predicted). A neighbour that does not follow leaves
    the cell off by up to ``share`` times its relative change.
    """
    if kmax == ZERO_K:
        return s, 0.0
    xo = m_old * _LIN_F[min(max(k_old - kmax, -2), 2) + 2]  # x_old in block kmax
    below = 0.0
    for q in range(8):
        below += u[q] * (u[q] < lw[q] * xo)
    rest = xo - beta * below  # x_old less what the neighbours below feed back
    if rest > 0.5 * xo:  # they feed back less than half of it
        ahead = (s - below) * xo / rest
        # A rising cell (beta * ahead >= x_old exactly when ahead >= s) is predicted,
        # and so is a falling one still fed mostly from above. One whose support was cut
        # off upstream can have all its neighbours below it for a while: predicting
        # those would take it to 0 and back every pass. (Predicting the falling cells
        # that overshot in the pass before: on the 1024² converge, the last full pass
        # leaves 36k cells beyond 1e-12 instead of 243k, and 5% fewer updates.)
        if ahead >= s or below <= 0.5 * s:
            return ahead, beta * below / xo
    return s, 0.0


# Resolution of the stored state: the log-activity L is a float64, so converting a cell
# into the linear form (x = e**L) carries up to ~2 ulp(L) of relative error, and
# ulp(L) <= 2 eps |L| <= 1.6e-13 |k| for a cell in block k. Once |L| > ~5000 that exceeds
# the default tolerance (1e-12), and a cell recomputed from freshly converted neighbours
# would always look moved: in a warm start such phantom changes spread through the whole
# far part of the map, in the order they spread rather than by activity (measured: one
# cell per pass along a 4,200-cell corridor of a 511² maze). Changes below 4 ulp(L) are
# not changes the state could hold, so they do not count.
_ULP_PER_BLOCK = 4 * 2 * 2.0**-52 * 512 * math.log(2.0)


@nb.njit(cache=True, inline="always")
def _rel_change(m_old, k_old, m_new, k_new):
    """|log x_new - log x_old| of two non-zero values in the linear form."""
    if k_old == k_new:
        return abs(m_new - m_old) / min(m_new, m_old)
    return abs(_to_log(m_new, k_new) - _to_log(m_old, k_old))


@nb.njit(cache=True, inline="always")
def _change_lin(m_old, k_old, m_new, k_new, beta, tol, inv_tol):
    """Did the cell move by more than ``tol`` (or the state's resolution)? Returns
    ``(moved, a, ka)``: a neighbour j behind a connection of weight w moves by more than
    the tolerance when ``a * w > x_j`` with x_j brought into block ``ka`` (see
    :func:`_moves_lin`).

    This is the rule of :func:`_gain` and :func:`_moves` in this form: a neighbour j moves
    by at most ``beta w x_i |dL_i| / x_j``, with |dm| / min(m) >= |dL| standing in for |dL|.
    """
    thr = max(tol, _ULP_PER_BLOCK * abs(k_old)) if k_old != ZERO_K else tol
    if k_old == k_new or k_old == k_new + 1 or k_new == k_old + 1:
        # the same block, or adjacent ones: compared as activities in the higher block
        m_hi = m_new if k_new >= k_old else m_old
        m_lo = m_old if k_new >= k_old else m_new
        if k_old != k_new:
            m_lo *= _LIN_DOWN
        lo = min(m_hi, m_lo)
        d = abs(m_hi - m_lo)
        if not d > thr * lo:
            return False, 0.0, 0  # within tol (this also covers x = 0 staying 0)
        if lo == 0.0:  # reached, or lost all support: the whole value is the change
            return True, beta * (m_hi + m_lo) * inv_tol, max(k_old, k_new)
        return True, beta * d / lo * max(m_hi, m_lo) * inv_tol, max(k_old, k_new)
    l_old = _to_log(m_old, k_old)
    l_new = _to_log(m_new, k_new)
    if l_old == NEG or l_new == NEG:
        # reached, or lost all support: the whole value is the change
        return True, beta * (m_old + m_new) * inv_tol, (k_new if l_old == NEG else k_old)
    if abs(l_new - l_old) <= thr:
        return False, 0.0, 0
    if l_new > l_old:
        return True, beta * abs(l_new - l_old) * m_new * inv_tol, k_new
    return True, beta * abs(l_new - l_old) * m_old * inv_tol, k_old


# -- the linear form by position -----------------------------------------------------------
#
# Both passes visit cells in order of decreasing activity, which scatters reads of cell-indexed
# arrays over the whole map: measured ~123 ns per refinement update on the 1024² converge,
# against ~16 ns for the same reads laid out in pass order. So the linear form gives each cell
# it converts a *position*, in the order cells are first read (one ring ahead of the ordered
# pass), and keeps everything per position: m and k (``pm``, ``pk``), flags (``pf``), and in
# row p of ``nb`` the positions of the cell's connected neighbours (``N``, a sentinel with
# x = 0, where there is no connection). Cells next to each other lie within one wavefront of
# each other in that order, so what a pass reads stays in cache; the heap holds positions too.
# ``rank`` maps cell -> position (-1: none) and ``cellof`` back.

P_ACTIVE = np.uint8(1)  # to recompute in the next refinement pass
P_MOVED = np.uint8(2)  # changed: its log-activity is written back
P_ORDER = np.uint8(4)  # listed in the pass order
P_GOAL = np.uint8(8)
P_OBSTACLE = np.uint8(16)
P_DONE = np.uint8(32)  # popped with support in the ordered pass
P_LINKED = np.uint8(64)  # its row of nb is filled
P_QUEUED = np.uint8(128)  # in the phase-0 queue


@nb.njit(cache=True, inline="always")
def _place(c, npos, rank, cellof, pm, pk, pf, L, kind):
    """Cell c's position, converting it into the next free one (``npos``) if it has none:
    ``(p, npos)``."""
    p = rank[c]
    if p >= 0:
        return p, npos
    rank[c] = npos
    cellof[npos] = c
    pm[npos], pk[npos] = _to_lin(L[c])
    kd = kind[c]
    pf[npos] = (P_GOAL if kd == GOAL else 0) | (P_OBSTACLE if kd == OBSTACLE else 0)
    return npos, npos + 1


@nb.njit(cache=True, inline="always")
def _link(p, npos, rank, cellof, pm, pk, pf, nb, L, kind, W, H, cc):
    """Fill row p of ``nb`` (once), placing the neighbours that have no position yet.
    Returns ``npos``."""
    if pf[p] & P_LINKED:
        return npos
    pf[p] |= P_LINKED
    j, ok = _links8(cellof[p], kind, W, H, cc)
    sentinel = cellof.shape[0] - 1
    for q in range(8):
        r = sentinel
        if ok[q]:
            r, npos = _place(j[q], npos, rank, cellof, pm, pk, pf, L, kind)
        nb[p, q] = r
    return npos


@nb.njit(cache=True, inline="always")
def _inputs_pos(p, pm, pk, nb, lw):
    """Position p's neighbours and lateral inputs (:func:`_block_sum`):
    ``(r, m, k, u, kmax)``."""
    r = (nb[p, 0], nb[p, 1], nb[p, 2], nb[p, 3], nb[p, 4], nb[p, 5], nb[p, 6], nb[p, 7])
    m = (pm[r[0]], pm[r[1]], pm[r[2]], pm[r[3]], pm[r[4]], pm[r[5]], pm[r[6]], pm[r[7]])
    k = (pk[r[0]], pk[r[1]], pk[r[2]], pk[r[3]], pk[r[4]], pk[r[5]], pk[r[6]], pk[r[7]])
    u, kmax = _block_sum(m, k, lw)
    return r, m, k, u, kmax


@nb.njit(cache=True, inline="always")
def _relax_pos(p, pm, pk, pf, nb, cellof, lw, consts, beta, tol, inv_tol):
    """Recompute position p in a refinement pass and mark the neighbours its change can
    move.

    Returns ``(out, marked)``: ``out`` 0 (within ``tol``), 1 (changed) or 2 (changed, and
    marked a cell that is not yet in the pass order); ``marked`` the cells it marked that
    were not marked yet.
    """
    f = pf[p]
    if f & P_OBSTACLE:
        return 0, 0
    r, m, k, u, kmax = _inputs_pos(p, pm, pk, nb, lw)
    s = u[0] + u[1] + u[2] + u[3] + u[4] + u[5] + u[6] + u[7]
    kd = GOAL if f & P_GOAL else 0
    m_old = pm[p]
    k_old = pk[p]
    share = 0.0
    if kd != GOAL:
        s, share = _ahead(u, s, kmax, m_old, k_old, lw, beta)
    m_new, k_new = _output_lin(cellof[p], kd, s, kmax, consts, beta)
    moved, a, ka = _change_lin(m_old, k_old, m_new, k_new, beta, tol, inv_tol)
    if not moved:
        return 0, 0
    pm[p] = m_new
    pk[p] = k_new
    pf[p] = f | P_MOVED
    sentinel = cellof.shape[0] - 1
    out = 1
    marked = 0
    # The value assumed the neighbours below follow this change. One that does not (fed
    # mostly by others) never moves enough to mark this cell, which would keep the error
    # for good (8.6e-10 in L on a 6x13 map after one obstacle): look again next pass.
    if share > 0.0 and share * _rel_change(m_old, k_old, m_new, k_new) > tol:
        pf[p] |= P_ACTIVE
        marked = 1
    for q in range(8):
        rq = r[q]
        if rq != sentinel and _moves_lin(a * lw[q], ka, m[q], k[q]):
            g = pf[rq]
            pf[rq] = g | P_ACTIVE
            marked += (g & P_ACTIVE) == 0
            if g & P_ORDER == 0:
                out = 2
    return out, marked


@nb.njit(cache=True, inline="always")
def _add_lin(r, g, mr, kr, bw, m_old, k_old, m_new, k_new, pm, pk):
    """Add a neighbour's rise from (m_old, k_old) to (m_new, k_new), times ``bw`` (beta w),
    to the value (mr, kr) of popped position r, as the linear update would. Returns
    P_MOVED if it did, else 0: a falling neighbour, the target, a saturated or unlit cell,
    or values more than one block apart are left to the refinement."""
    if g & P_GOAL or kr == 0 or mr == 0.0:
        return np.uint8(0)
    d_new = k_new - kr
    d_old = k_old - kr
    if d_new < -1 or d_new > 1 or (m_old != 0.0 and (d_old < -1 or d_old > 1)):
        return np.uint8(0)
    x_new = m_new * _LIN_F[d_new + 2]
    x_old = m_old * _LIN_F[d_old + 2] if m_old != 0.0 else 0.0
    if not x_new > x_old:
        return np.uint8(0)
    m = mr + bw * (x_new - x_old)
    if m >= _LIN_UP:
        if kr == -1:
            pm[r] = 1.0  # g saturates (eq. (4))
            pk[r] = 0
            return P_MOVED
        pm[r] = m * _LIN_DOWN
        pk[r] = kr + 1
        return P_MOVED
    pm[r] = m
    return P_MOVED


@nb.njit(cache=True, nogil=True, _nrt=False)  # type: ignore[call-overload]
def _phase1_lin(
    L, kind, W, H, clw, lw, consts, tol, max_updates, updates, order, norder,
    hkey, hid, pos, n, npos, rank, cellof, pm, pk, pf, nb,
):  # fmt: skip
    """Phase 1 of :func:`solve` in the linear form (discrete model, 8 neighbours, no soft
    margin), on positions: the heap and ``order`` hold positions. Returns
    ``(updates, norder, n, npos)``, ``n`` the positions left in the heap.

    A popped cell cannot see the neighbours popped after it, and that missing feedback
    accumulates along paths (7e-2 in L after this pass on the 1024² converge). So each
    rise is also added into the neighbours already popped (:func:`_add_lin`), exactly as
    the linear update would add it: 6.5e-4 after the pass, one full refinement pass fewer
    (3.41M -> 3.05M updates). And so is its echo, what that neighbour's rise feeds back
    into the cell: 5e-5 after the pass, 2.67M updates (0.96 of the time). The neighbours'
    other neighbours are not told (that cost 1.4 times the time for 2.54M updates), so the
    caller refines every placed cell afterwards.
    """
    cc = consts[8] > 0.0
    beta = math.exp(consts[1])
    inv_tol = 1.0 / tol
    sentinel = cellof.shape[0] - 1
    last = W * H - 1
    while n > 0 and updates < max_updates:
        p, n = _pop(hkey, hid, pos, n)
        f = pf[p]
        if f & P_ORDER == 0:
            f |= P_ORDER
            order[norder] = p
            norder += 1
        pf[p] = f
        npos = _link(p, npos, rank, cellof, pm, pk, pf, nb, L, kind, W, H, cc)
        r, m, k, u, kmax = _inputs_pos(p, pm, pk, nb, lw)
        s = u[0] + u[1] + u[2] + u[3] + u[4] + u[5] + u[6] + u[7]
        kd = GOAL if f & P_GOAL else 0
        m_new, k_new = _output_lin(cellof[p], kd, s, kmax, consts, beta)
        updates += 1
        if m_new == 0.0:
            continue  # no support yet; a neighbour will push it again
        pf[p] |= P_DONE
        m_old = pm[p]
        k_old = pk[p]
        if not _change_lin(m_old, k_old, m_new, k_new, beta, tol, inv_tol)[0]:
            continue
        pm[p] = m_new
        pk[p] = k_new
        pf[p] |= P_MOVED
        v = _key_lin(m_new, k_new)
        for q in range(8):
            rq = r[q]
            if rq == sentinel:
                continue
            g = pf[rq]
            if g & P_DONE:
                bw = beta * lw[q]
                added = _add_lin(rq, g, m[q], k[q], bw, m_old, k_old, m_new, k_new, pm, pk)
                pf[rq] = g | added
                if added:  # and its echo: what rq's rise adds back into this cell
                    _add_lin(p, pf[p], pm[p], pk[p], bw, m[q], k[q], pm[rq], pk[rq], pm, pk)
            else:
                if pos[rq] < 0:
                    # First in the heap: its pop will read the map rows around it
                    # (_link), long enough from now for the loads to arrive.
                    _prefetch(nb, rq)
                    c = np.int64(cellof[rq])
                    for cq in (max(c - W, 0), c, min(c + W, last)):
                        _prefetch(rank, cq)
                        _prefetch(L, cq)
                n = _push(hkey, hid, pos, n, v + clw[q], rq)
    return updates, norder, n, npos


# How many cells ahead the refinement pass prefetches the neighbour table row.
_PREFETCH = 8


@nb.njit(cache=True, nogil=True, _nrt=False)  # type: ignore[call-overload]
def _refine_lin(
    L, kind, W, H, lw, consts, tol, max_updates, passes, max_passes, updates, order, norder,
    active, npos, rank, cellof, pm, pk, pf, nb,
):  # fmt: skip
    """Phase 2 of :func:`solve` in the linear form, on positions, after
    :func:`_phase1_lin` (``passes``: the passes already made; ``active``: how many cells
    are marked). Stops as soon as no cell is marked, not after a pass that recomputes
    nothing. Returns ``(passes, updates, norder, npos, t)``, ``t`` where in the order the
    last pass stopped (``norder`` when it ended)."""
    cc = consts[8] > 0.0
    beta = math.exp(consts[1])
    inv_tol = 1.0 / tol
    sentinel = cellof.shape[0] - 1
    t = norder
    while active > 0 and updates < max_updates and passes < max_passes:
        t = 0
        while t < norder and active > 0 and updates < max_updates:
            p = order[t]
            if t + _PREFETCH < norder:
                _prefetch(nb, order[t + _PREFETCH])
            t += 1
            if pf[p] & P_ACTIVE == 0:
                continue
            pf[p] &= ~P_ACTIVE
            r, marked = _relax_pos(p, pm, pk, pf, nb, cellof, lw, consts, beta, tol, inv_tol)
            updates += 1
            active += marked - 1
            if r == 2:  # neighbours that must join the pass, at its end
                for q in range(8):
                    rq = nb[p, q]
                    if rq != sentinel and pf[rq] & (P_ACTIVE | P_ORDER) == P_ACTIVE:
                        pf[rq] |= P_ORDER
                        order[norder] = rq
                        norder += 1
                        npos = _link(rq, npos, rank, cellof, pm, pk, pf, nb, L, kind, W, H, cc)
        passes += 1
    return passes, updates, norder, npos, t


# Renumber the positions in pass order when at least this many are in it and most steps
# of the pass jump more than _NEAR positions (see _solve_lin). Measured: on a goal moved
# across the 1024² map the refinement took 161 ns per update in phase 0's numbering
# against 67 in a converge from scratch, where no step jumps that far; 61% of the steps
# did on a moved goal on 512², 26% on a 511² maze, whose numbering already follows its
# corridors.
_RELAYOUT_MIN = 20_000
_NEAR = 4096


@nb.njit(cache=True, inline="always")
def _far_steps(order, norder):
    """How many consecutive entries of the pass order lie more than _NEAR positions apart."""
    far = 0
    for t in range(1, norder):
        if abs(np.int64(order[t]) - np.int64(order[t - 1])) > _NEAR:
            far += 1
    return far


@nb.njit(cache=True, nogil=True, _nrt=False)  # type: ignore[call-overload]
def _relayout(norder, npos, order, rank, cellof, pm, pk, pf, nb, perm, spare):
    """Renumber positions so that ``order[t] == t``: the ones in the pass order first, in
    that order, then the other placed ones. Gathers every per-position row (``cellof``,
    ``pm``, ``pk``, ``pf``, ``nb``) into ``spare`` (arrays of the same shapes), which the
    caller then uses instead, with the filled ``nb`` rows and ``rank`` mapped to the new
    numbers; values and the pass order stay as they were. ``perm``: scratch of one int32
    per position.

    A gather rather than swaps in place: the loads are independent, where a chain of swaps
    waits for each cache miss in turn (80 ms on the 1024² goal move).
    """
    cellof2, pm2, pk2, pf2, nb2 = spare
    sentinel = cellof.shape[0] - 1
    k = norder
    for p in range(npos):
        if pf[p] & P_ORDER == 0:
            order[k] = p  # after the pass order (order has a slot for every cell)
            k += 1
    for t in range(npos):
        perm[order[t]] = t
    for t in range(npos):
        p = order[t]
        cellof2[t] = cellof[p]
        pm2[t] = pm[p]
        pk2[t] = pk[p]
        f = pf[p]
        pf2[t] = f
        for q in range(8):
            r = nb[p, q]
            nb2[t, q] = perm[r] if f & P_LINKED and r != sentinel else r
    pm2[sentinel] = 0.0
    pk2[sentinel] = ZERO_K
    pf2[sentinel] = 0
    for t in range(npos):
        rank[cellof2[t]] = t
    for t in range(norder):
        order[t] = t


@nb.njit(cache=True, inline="always")
def _dropped(m_old, k_old, m_new, k_new, keep):
    """Did the value fall below ``keep`` times what it was (``keep`` = e**-drop_tol < 1)?"""
    if m_new == 0.0 or k_new < k_old - 1:
        return True
    if k_new > k_old:
        return False
    if k_new < k_old:
        m_new *= _LIN_DOWN
    return m_new < keep * m_old


@nb.njit(cache=True, inline="always")
def _enqueue(i, flags, bit, fifo, tail, nq, N):
    """Queue cell or position ``i`` in phase 0's ring ``fifo`` unless its ``bit`` of
    ``flags`` says it is queued already: ``(tail, nq)``."""
    if flags[i] & bit:
        return tail, nq
    flags[i] |= bit
    fifo[tail] = i
    return (tail + 1) % N, nq + 1


@nb.njit(cache=True, nogil=True, _nrt=False)  # type: ignore[call-overload]
def _solve_lin(
    L, kind, W, H, cdx, cdy, clw, consts, seeds, refine, tol, drop_tol, max_updates,
    max_passes, pos, hkey, hid, order, fifo, rank, cellof, pm, pk, pf, nb, pv, spare,
):  # fmt: skip
    """:func:`solve` in the linear form (discrete model, 8 neighbours, no soft margin), on
    positions: phase 0 as in the log domain, then :func:`_phase1_lin` and
    :func:`_refine_lin`; hands back what is left as :func:`solve` does and cleans up.

    Phase 0 keeps each visited position's latest value as a heap key in ``pv`` (NaN: not
    moved), so the heap is seeded only once the invalidation has settled (see solve).
    Returns ``(passes, updates, n, m)``.
    """
    N = W * H
    lw = (
        math.exp(clw[0]), math.exp(clw[1]), math.exp(clw[2]), math.exp(clw[3]),
        math.exp(clw[4]), math.exp(clw[5]), math.exp(clw[6]), math.exp(clw[7]),
    )  # fmt: skip
    cc = consts[8] > 0.0
    beta = math.exp(consts[1])
    inv_tol = 1.0 / tol
    keep = math.exp(-drop_tol)
    sentinel = cellof.shape[0] - 1
    pm[sentinel] = 0.0
    pk[sentinel] = ZERO_K
    pf[sentinel] = 0
    # Counters passed to _phase1_lin start as int64, not the literal 0: numba would
    # compile the callee once for Literal[int](0) and again for int64 (so for
    # _phase1_log in _solve_log).
    npos = np.int64(0)
    norder = np.int64(0)
    updates = 0
    # The refine list first: placed in its pass order, not pushed, linked after phase 0.
    for t in range(refine.shape[0]):
        p, npos = _place(refine[t], npos, rank, cellof, pm, pk, pf, L, kind)
        if pf[p] & P_ORDER == 0:
            pf[p] |= P_DONE | P_ORDER | P_ACTIVE
            order[norder] = p
            norder += 1
    # Phase 0: the seeds and their neighbours, then the cells that lost their support.
    head = 0
    tail = 0
    nq = 0
    for t in range(seeds.shape[0]):
        c = seeds[t]
        x = c % W
        y = c // W
        for kk in range(-1, 8):
            j = c if kk < 0 else _offset(x, y, kk, W, H, cdx, cdy)
            if j >= 0:
                p, npos = _place(j, npos, rank, cellof, pm, pk, pf, L, kind)
                tail, nq = _enqueue(p, pf, P_QUEUED, fifo, tail, nq, N)
    while nq > 0:
        p = fifo[head]
        head = (head + 1) % N
        nq -= 1
        pf[p] &= ~P_QUEUED
        npos = _link(p, npos, rank, cellof, pm, pk, pf, nb, L, kind, W, H, cc)
        f = pf[p]
        m_new = 0.0
        k_new = ZERO_K
        if f & P_OBSTACLE == 0:
            r, m, k, u, kmax = _inputs_pos(p, pm, pk, nb, lw)
            s = u[0] + u[1] + u[2] + u[3] + u[4] + u[5] + u[6] + u[7]
            kd = GOAL if f & P_GOAL else 0
            m_new, k_new = _output_lin(cellof[p], kd, s, kmax, consts, beta)
        updates += 1
        m_old = pm[p]
        k_old = pk[p]
        if m_old != 0.0 and _dropped(m_old, k_old, m_new, k_new, keep):
            pm[p] = 0.0
            pk[p] = ZERO_K
            pf[p] = f | P_MOVED
            pv[p] = np.nan
            for q in range(8):
                rq = nb[p, q]
                if rq != sentinel and pm[rq] != 0.0:
                    tail, nq = _enqueue(rq, pf, P_QUEUED, fifo, tail, nq, N)
        elif _change_lin(m_old, k_old, m_new, k_new, beta, tol, inv_tol)[0]:
            pv[p] = _to_log(m_new, k_new)
        else:
            pv[p] = np.nan
    # Seed the heap: the moved positions at their new values, and each valid one offers
    # its support to the neighbours left without any. Visited positions are the linked ones.
    n = np.int64(0)
    for p in range(npos):
        if pf[p] & P_LINKED == 0:
            continue
        key = pv[p]
        moved = key == key
        if moved:
            n = _push(hkey, hid, pos, n, key, p)
        if pm[p] != 0.0:
            v = key if moved else _to_log(pm[p], pk[p])
            for q in range(8):
                rq = nb[p, q]
                if rq != sentinel and pm[rq] == 0.0 and pf[rq] & P_OBSTACLE == 0:
                    n = _push(hkey, hid, pos, n, v + clw[q], rq)
    for t in range(norder):
        npos = _link(order[t], npos, rank, cellof, pm, pk, pf, nb, L, kind, W, H, cc)
    max_updates += updates  # see solve
    # An empty heap (a run resumed with only cells to refine) makes no ordered pass, so
    # every pass of max_passes goes to refining: with max_passes=1 each call still gains.
    passes = 1 if n > 0 else 0
    updates, norder, n, npos = _phase1_lin(
        L, kind, W, H, clw, lw, consts, tol, max_updates, updates, order, norder,
        hkey, hid, pos, n, npos, rank, cellof, pm, pk, pf, nb,
    )  # fmt: skip
    # Phase 1 added rises into popped cells without telling their popped neighbours: every
    # placed cell is refined (or handed back for refining).
    for t in range(norder):
        pf[order[t]] |= P_ACTIVE
    # Positions are numbered as cells are first read, which the ordered pass does one ring
    # ahead of itself, so the passes read them in memory order. Cells that phase 0 placed
    # are numbered in the order the invalidation spread instead (from an old goal, say),
    # and a pass over them can read all over memory: then renumber them in pass order.
    if n == 0 and norder >= _RELAYOUT_MIN and 2 * _far_steps(order, norder) >= norder:
        _relayout(norder, npos, order, rank, cellof, pm, pk, pf, nb, hid, spare)
        cellof, pm, pk, pf, nb = spare
    stop = norder
    if n == 0:  # every cell in the order is marked (above)
        passes, updates, norder, npos, stop = _refine_lin(
            L, kind, W, H, lw, consts, tol, max_updates, passes, max_passes, updates, order,
            norder, norder, npos, rank, cellof, pm, pk, pf, nb,
        )  # fmt: skip
    # Hand back what is left to do, back in cells, and clean the workspace. Placed cells
    # that are not ACTIVE agree with their neighbours: only the ACTIVE ones need refining.
    # The list starts where the last pass stopped, so the next call goes on with it
    # (started from the top each time, a call shorter than a pass never reached the end).
    for t in range(n):
        p = hid[t]
        pos[p] = -1
        hid[t] = cellof[p]
    m = 0
    for e in range(norder):
        p = order[(stop + e) % norder]
        if pf[p] & P_ACTIVE:
            fifo[m] = cellof[p]
            m += 1
    for p in range(npos):
        c = cellof[p]
        if pf[p] & P_MOVED:
            L[c] = _to_log(pm[p], pk[p])
        rank[c] = -1
    return passes, updates, n, m


@nb.njit(cache=True, nogil=True, _nrt=False)  # type: ignore[call-overload]
def _refine_log(
    L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts, tol, max_updates, passes,
    max_passes, updates, flags, order, norder, table,
):  # fmt: skip
    """Phase 2 of :func:`solve` in the log domain (any model and connection table), after
    ``passes`` passes. Returns ``(passes, updates, norder, t)``, ``t`` where in the order
    the last pass stopped (``norder`` when it ended)."""
    K = cdx.shape[0]
    log_tol = math.log(tol)
    pending = True
    t = norder
    while pending and updates < max_updates and passes < max_passes:
        pending = False
        t = 0
        while t < norder and updates < max_updates:
            i = order[t]
            t += 1
            if flags[i] & ACTIVE == 0:
                continue
            flags[i] &= ~ACTIVE
            loop = 0.0
            if consts[0] != 0.0:
                if table is None:
                    v, loop = _shunting_ahead(i, L, kind, pen, W, H, clw, consts)
                else:
                    v, loop = _shunting_ahead_table(
                        i, L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts
                    )
            else:
                v = _equilibrium(
                    i, L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts, table
                )
            updates += 1
            if not _significant(L[i], v, tol):
                continue
            old = L[i]
            L[i] = v
            # As in _relax_pos: a predicted value whose neighbours below do not follow
            # is looked at again next pass (1.1e-8 in L after one obstacle on small
            # soft-margin maps, 3.7e-12 now).
            if loop * abs(v - old) > tol:
                flags[i] |= ACTIVE
                pending = True
            gain = _gain(old, v, consts, log_tol)
            x = i % W
            y = i // W
            for kk in range(K):
                j = _offset(x, y, kk, W, H, cdx, cdy)
                if j < 0 or kind[j] == OBSTACLE:
                    continue
                pj = pen[j] if pen is not None else 0.0
                if flags[j] & ACTIVE == 0 and _moves(gain, L[j], pj, kk, clw):
                    flags[j] |= ACTIVE
                    pending = True
                    if flags[j] & INORDER == 0:
                        flags[j] |= INORDER
                        order[norder] = j
                        norder += 1
        passes += 1
    return passes, updates, norder, t


@nb.njit(cache=True, nogil=True, _nrt=False)  # type: ignore[call-overload]
def _phase1_log(
    L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts, tol, max_updates, updates,
    flags, order, norder, hkey, hid, pos, n, table,
):  # fmt: skip
    """Phase 1 of :func:`solve` in the log domain (any model and connection table).
    Returns ``(n, updates, norder)``, ``n`` the cells left in the heap."""
    K = cdx.shape[0]
    log_tol = math.log(tol)
    while n > 0 and updates < max_updates:
        i, n = _pop(hkey, hid, pos, n)
        v = _equilibrium(i, L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts, table)
        updates += 1
        if v == NEG:
            continue  # no support yet; a neighbour will push it again
        flags[i] |= DONE
        if flags[i] & INORDER == 0:
            flags[i] |= INORDER
            order[norder] = i
            norder += 1
        if not _significant(L[i], v, tol):
            continue
        old = L[i]
        L[i] = v
        gain = _gain(old, v, consts, log_tol)
        x = i % W
        y = i // W
        # Neighbours by offset only: one not really connected (a cut corner) is merely
        # recomputed from its own connections, which is cheaper than testing them here.
        for kk in range(K):
            j = _offset(x, y, kk, W, H, cdx, cdy)
            if j < 0 or kind[j] == OBSTACLE:
                continue
            if flags[j] & DONE:
                pj = pen[j] if pen is not None else 0.0
                if flags[j] & ACTIVE == 0 and _moves(gain, L[j], pj, kk, clw):
                    flags[j] |= ACTIVE
            else:
                n = _push(hkey, hid, pos, n, v + clw[kk], j)
    return n, updates, norder


# -- the fixed-point solver ---------------------------------------------------------------


# The solver's kernels are compiled with _nrt=False (an option numba's own library code
# uses, absent from its public docs and stubs): without numba's runtime there is no
# reference counting of the arrays handed to every inlined helper; with it, a profile of
# the 1024² converge spent 26% of its time in the atomic NRT_incref/NRT_decref. The price:
# they may not allocate, so they report into the workspace (frontier in hid, the refine
# list in fifo) instead of returning arrays.
def solve(
    L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts,
    seeds, refine, tol, drop_tol, max_updates, max_passes,
    flags, pos, hkey, hid, order, fifo, rank, cellof, pm, pk, pf, nb, pv, spare, table,
) -> Any:  # fmt: skip
    """Bring the landscape to its fixed point after the inputs of ``seeds`` changed.

    ``refine`` lists cells a previous, interrupted run had already placed but not yet
    refined: they rejoin the pass order directly instead of going through the heap.

    Returns ``(passes, updates, n_frontier, n_refine)``, both counts 0 when the fixed point
    was reached. Otherwise ``max_updates`` cell updates or ``max_passes`` passes were spent
    after phase 0, which always runs to its end (counting it in would let the frontier of
    an interrupted run, resumed as seeds with their neighbours, use up a small budget
    before the ordered pass gained anything, call after call):
    ``hid[:n_frontier]`` holds the cells still waiting in the ordered pass (pass them as
    ``seeds``) and ``fifo[:n_refine]`` the placed cells still changing, in pass order (pass
    them as ``refine``); copy both before the next call. The workspace arrays (``flags``
    zero, ``pos`` and ``rank`` -1) are left as they were found; ``cellof``, ``pm``, ``pk``,
    ``pf``, ``nb`` and ``pv`` (N + 1 rows each) hold the linear form by position during the
    run (see :func:`_solve_lin`); the log domain's phase 0 borrows ``cellof`` and ``pm``.
    ``spare``: a second ``(cellof, pm, pk, pf, nb)`` for renumbering them (:func:`_relayout`),
    touched only then.
    ``table``: None for the plain 8-neighbour table, else ``cdx`` (see _equilibrium).
    ``pen``: soft mode's attenuation per cell (log units), or None without it (compiled
    out the same way).
    """
    # Chosen here rather than in a compiled branch, so that a network compiles only the
    # form it runs: the two together took 33 s to compile, the linear form alone 18 s.
    if consts[9] > 0.0 and table is None and pen is None:
        return _solve_lin(
            L, kind, W, H, cdx, cdy, clw, consts, seeds, refine, tol, drop_tol, max_updates,
            max_passes, pos, hkey, hid, order, fifo, rank, cellof, pm, pk, pf, nb, pv, spare,
        )  # fmt: skip
    return _solve_log(
        L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts, seeds, refine, tol,
        drop_tol, max_updates, max_passes, flags, pos, hkey, hid, order, fifo, rank, cellof,
        pm, table,
    )  # fmt: skip


@nb.njit(cache=True, nogil=True, _nrt=False)  # type: ignore[call-overload]
def _solve_log(
    L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts, seeds, refine, tol, drop_tol,
    max_updates, max_passes, flags, pos, hkey, hid, order, fifo, rank, cellof, pm, table,
):  # fmt: skip
    """:func:`solve` in the log domain: any model, connection table and soft margin."""
    N = W * H
    K = cdx.shape[0]
    updates = 0
    norder = np.int64(0)
    for s in range(refine.shape[0]):
        c = refine[s]
        if flags[c] & INORDER == 0:
            flags[c] |= DONE | INORDER | ACTIVE
            order[norder] = c
            norder += 1
    # Phase 0: invalidate cells whose value fell by more than drop_tol; queue the rest of
    # the inconsistent cells for phase 1.
    head = 0
    tail = 0
    nq = 0
    for s in range(seeds.shape[0]):
        c = seeds[s]
        x = c % W
        y = c // W
        for kk in range(-1, K):
            j = c if kk < 0 else _offset(x, y, kk, W, H, cdx, cdy)
            if j >= 0:
                tail, nq = _enqueue(j, flags, QUEUED, fifo, tail, nq, N)
    # Each cell's latest value is kept by visit (cell in cellof, value in pm, its slot in
    # rank) and the heap is seeded only once the invalidation has settled: a key taken
    # before a neighbour was invalidated is too high, pops the cell too early and puts it
    # ahead of its supports in the pass order (a moved goal took 32 passes instead of 4).
    nv = 0
    while nq > 0:
        i = fifo[head]
        head = (head + 1) % N
        nq -= 1
        flags[i] &= ~QUEUED
        v = _equilibrium(i, L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts, table)
        updates += 1
        old = L[i]
        if old > NEG and (v == NEG or v < old - drop_tol):
            L[i] = NEG
            v = NEG
            x = i % W
            y = i // W
            for kk in range(K):
                j = _offset(x, y, kk, W, H, cdx, cdy)
                if j >= 0 and L[j] > NEG:
                    tail, nq = _enqueue(j, flags, QUEUED, fifo, tail, nq, N)
        if rank[i] < 0:
            rank[i] = nv
            cellof[nv] = i
            nv += 1
        pm[rank[i]] = v
    n = np.int64(0)
    for t in range(nv):
        i = cellof[t]
        rank[i] = -1
        v = pm[t]
        if _significant(L[i], v, tol):
            n = _push(hkey, hid, pos, n, v, i)
        if L[i] > NEG:
            # Offer this valid cell's support to invalidated neighbours.
            x = i % W
            y = i // W
            for kk in range(K):
                j = _connected(x, y, kk, W, H, kind, cdx, cdy, mptr, mdx, mdy)
                if j >= 0 and L[j] == NEG and kind[j] != OBSTACLE:
                    n = _push(hkey, hid, pos, n, v + clw[kk], j)
    # Phase 1: one Gauss-Seidel pass in order of decreasing activity.
    # Phase 2: Gauss-Seidel passes in that order over the cells still changing.
    passes = 1 if n > 0 else 0  # as in _solve_lin
    max_updates += updates
    n, updates, norder = _phase1_log(
        L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts, tol, max_updates,
        updates, flags, order, norder, hkey, hid, pos, n, table,
    )  # fmt: skip
    stop = norder
    if n == 0:
        passes, updates, norder, stop = _refine_log(
            L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts, tol, max_updates,
            passes, max_passes, updates, flags, order, norder, table,
        )  # fmt: skip
    # Hand back what is left to do, and clean the workspace. Placed cells that are not
    # ACTIVE agree with their neighbours: only the ACTIVE ones need refining later. The
    # list starts where the last pass stopped (as in _solve_lin).
    for t in range(n):
        pos[hid[t]] = -1
    m = 0
    for e in range(norder):
        i = order[(stop + e) % norder]
        if flags[i] & ACTIVE:
            fifo[m] = i
            m += 1
        flags[i] = 0
    return passes, updates, n, m


# -- roll-out ------------------------------------------------------------------------------

# The 8 moves in navigation.MOVES order (straight first); ties keep the first.
_MX = np.array([1, 0, -1, 0, 1, -1, -1, 1], np.int64)
_MY = np.array([0, 1, 0, -1, 1, 1, -1, -1], np.int64)
SEEN = np.uint8(64)


@nb.njit(cache=True, nogil=True)
def rollout(L, kind, W, H, start, goal, cc, diag_pen, turn_tol, limit, flags):
    """Follow eq. (5) from ``start`` as navigation.choose_move does (no visited flags).

    Among the better neighbours a diagonal one scores ``L - diag_pen`` (the move rule).

    Returns ``(cells, stuck)``: the cell indices of the path, start first, and whether it
    stopped before the goal because no better neighbour was left or it would revisit one.
    ``flags`` is scratch (its SEEN bit is clear on entry and on exit).
    """
    # Grown by doubling: a buffer of the whole map (8 B/cell) cost a page-mapping system
    # call on every call on large maps.
    path = np.empty(min(limit, 4 * (W + H)), np.int64)
    path[0] = start
    npath = 1
    flags[start] |= SEEN
    c = start
    hx = 0
    hy = 0
    stuck = False
    while c != goal and npath < limit:
        x = c % W
        y = c // W
        here = L[c] if kind[c] != OBSTACLE else NEG
        best = -1
        best_v = NEG
        for k in range(8):
            nx = x + _MX[k]
            ny = y + _MY[k]
            if nx < 0 or ny < 0 or nx >= W or ny >= H:
                continue
            j = ny * W + nx
            if kind[j] == OBSTACLE:
                continue
            if k >= 4 and not cc and kind[y * W + nx] == OBSTACLE and kind[ny * W + x] == OBSTACLE:
                continue
            if not L[j] > here:
                continue
            v = L[j] - diag_pen if k >= 4 else L[j]
            if v > best_v:
                best = j
                best_v = v
        if best < 0:
            stuck = True
            break
        if hx != 0 or hy != 0:
            # Least turning: keep the heading when that neighbour is tied with the best.
            ax = x + hx
            ay = y + hy
            if 0 <= ax < W and 0 <= ay < H:
                a = ay * W + ax
                va = L[a] - diag_pen if hx != 0 and hy != 0 else L[a]
                ok = kind[a] != OBSTACLE and L[a] > here and va >= best_v - turn_tol
                if ok and hx != 0 and hy != 0 and not cc:
                    ok = kind[y * W + ax] != OBSTACLE or kind[ay * W + x] != OBSTACLE
                if ok:
                    best = a
        if flags[best] & SEEN:
            stuck = True
            break
        hx = best % W - x
        hy = best // W - y
        c = best
        flags[c] |= SEEN
        if npath == path.shape[0]:
            grown = np.empty(min(limit, 2 * npath), np.int64)
            # A loop, not grown[:npath] = path: the slice assignment compiles numba's
            # shape-mismatch error message, 3-5 s of the first plan's compile.
            for t in range(npath):
                grown[t] = path[t]
            path = grown
        path[npath] = c
        npath += 1
    for t in range(npath):
        flags[path[t]] &= ~SEEN
    return path[:npath].copy(), stuck


@nb.njit(cache=True, nogil=True)
def path_shape(xs, ys):
    """Straight steps, diagonal steps and turns of a path of cells (xs[t], ys[t]), and the
    first t whose step is no move to a neighbour (-1: none; the counts stop there). A cell
    repeated (the vehicle waited) is no step, and a turn is counted between moves."""
    straight = 0
    diagonal = 0
    turns = 0
    px = 0
    py = 0
    for t in range(1, xs.shape[0]):
        dx = xs[t] - xs[t - 1]
        dy = ys[t] - ys[t - 1]
        if dx > 1 or dx < -1 or dy > 1 or dy < -1:
            return straight, diagonal, turns, t
        if dx == 0 and dy == 0:
            continue
        if dx != 0 and dy != 0:
            diagonal += 1
        else:
            straight += 1
        if (px != 0 or py != 0) and (dx != px or dy != py):
            turns += 1
        px = dx
        py = dy
    return straight, diagonal, turns, -1


# -- clearance -----------------------------------------------------------------------------


@nb.njit(cache=True, nogil=True)
def nearest_blocked(blocked, W, H, cells, rmax):
    """Euclidean distance (cells) from each cell to the nearest ``blocked`` cell.

    Searches square rings outwards and stops once a ring cannot hold anything nearer (ring
    r is at least r away), so on cluttered maps it reads a few dozen cells per query
    instead of transforming the whole map. Returns -1 where nothing lies within Chebyshev
    distance ``rmax`` and the answer is therefore not known.
    """
    out = np.empty(cells.shape[0], np.float64)
    far = 1 << 62
    for t in range(cells.shape[0]):
        c = cells[t]
        x = c % W
        y = c // W
        best2 = 0 if blocked[c] else far
        r = 1
        while r <= rmax and r * r < best2:
            # Ring r clipped to the map, row by row: its top and bottom rows whole, the
            # rows between only at x - r and x + r. Integer squares keep it exact (a
            # version with a bounds test per cell in floats ran 8x slower).
            x0 = max(x - r, 0)
            x1 = min(x + r, W - 1)
            for py in range(max(y - r, 0), min(y + r, H - 1) + 1):
                dy2 = (py - y) * (py - y)
                row = py * W
                if py == y - r or py == y + r:
                    for px in range(x0, x1 + 1):
                        if blocked[row + px]:
                            best2 = min(best2, (px - x) * (px - x) + dy2)
                else:
                    if x - r >= 0 and blocked[row + x - r]:
                        best2 = min(best2, r * r + dy2)
                    if x + r < W and blocked[row + x + r]:
                        best2 = min(best2, r * r + dy2)
            r += 1
        out[t] = math.sqrt(best2) if best2 <= r * r else -1.0
    return out


# -- the whole path query ------------------------------------------------------------------


@nb.njit(cache=True, nogil=True)
def plan(L, kind, real, W, H, start, goal, cc, diag_pen, turn_tol, limit, flags, rmax):
    """:func:`rollout`, :func:`path_shape` and :func:`nearest_blocked` (over ``real``,
    Chebyshev radius ``rmax``) in one call: on a replan the dispatch of each compiled call
    and its numpy glue cost as much as the work (measured ~50 us of ~150 us, cold caches).

    Returns ``(xs, ys, stuck, straight, diagonal, turns, clearance)``.
    """
    cells, stuck = rollout(L, kind, W, H, start, goal, cc, diag_pen, turn_tol, limit, flags)
    xs = cells % W
    ys = cells // W
    straight, diagonal, turns, _ = path_shape(xs, ys)  # a roll-out never jumps
    clearance = nearest_blocked(real, W, H, cells, rmax)
    return xs, ys, stuck, straight, diagonal, turns, clearance
