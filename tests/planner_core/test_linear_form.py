"""Phase 2 of the solver in the linear form m * 2**(512 k) against the log-domain phase 2.

The plain discrete model refines in the linear form; any soft margin sends it through the
log domain. A soft margin of zero attenuation is the same model, so handing the kernel an
all-zero ``pen`` instead of None runs the same solve the other way.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracle import random_map, serpentine

from planner_core import GridMap, Network, Params, _kernels
from planner_core.landscape import reference_step
from planner_core.network import _DROP_TOL, _Positions, _Workspace


def _solve(net, L, seeds, pen, ws, *, max_updates=1 << 62, refine=None, max_passes=1 << 30):
    h, w = net.grid.shape
    c = net._conn
    refine = np.empty(0, np.int64) if refine is None else refine
    ps = _Positions(net.grid.n_cells)
    return _kernels.solve(
        L, net._kind.reshape(-1), pen, w, h, c.dx, c.dy, c.log_w, c.mid_ptr, c.mid_dx,
        c.mid_dy, net._consts, seeds, refine, net.params.tolerance, _DROP_TOL,
        max_updates, max_passes, ws.flags, ws.pos, ws.hkey, ws.hid, ws.order, ws.fifo, ws.rank,
        ps.cellof, ps.pm, ps.pk, ps.pf, ps.nb, ps.pv, ps.spare, None,
    )  # fmt: skip


def _assert_clean(ws):
    assert not ws.flags.any()
    assert (ws.pos == -1).all()
    assert (ws.rank == -1).all()


def _both_ways(net, L0, seeds):
    """The landscape after solving from ``L0`` in the linear form and in the log domain."""
    n = net.grid.n_cells
    out = []
    for pen in (None, np.zeros(n, np.float32)):
        L = L0.copy()
        ws = _Workspace(n)
        _, _, n_frontier, n_refine = _solve(net, L, seeds, pen, ws)
        assert n_frontier == 0 and n_refine == 0
        _assert_clean(ws)
        out.append(L)
    return out


def _assert_same_landscape(lin, log, tol):
    assert np.array_equal(np.isneginf(lin), np.isneginf(log))
    f = np.isfinite(log)
    # both stop within tol per cell; the difference accumulates along a path
    assert np.all(np.abs(lin[f] - log[f]) <= 1e-9 * np.maximum(1.0, np.abs(log[f])) + 1e3 * tol)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(2, 30),
    st.integers(2, 30),
    st.integers(0, 2**32 - 1),
    st.booleans(),
    st.sampled_from([1e-12, 1e-9, 1e-6]),
)
def test_linear_refinement_equals_log_domain(h, w, seed, cc, tol):
    blocked, start, goal = random_map(np.random.default_rng(seed), h, w)
    params = Params(corner_cutting=cc, tolerance=tol)
    net = Network(GridMap.from_array(blocked), goal, start, params)
    seeds = np.unique(np.concatenate(net._pending))
    lin, log = _both_ways(net, net._L.reshape(-1), seeds)
    _assert_same_landscape(lin, log, tol)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.booleans())
def test_linear_refinement_after_a_moved_obstacle(seed, cc):
    rng = np.random.default_rng(seed)
    blocked, start, goal = random_map(rng, 24, 24)
    net = Network(GridMap.from_array(blocked), goal, None, Params(corner_cutting=cc))
    net.converge()
    free = np.argwhere(~blocked)
    x, y = (int(v) for v in free[rng.integers(len(free))][::-1])
    if (x, y) == goal:
        return
    net.upsert_obstacle("car", [(x, y)])
    seeds = np.unique(np.concatenate(net._pending))
    lin, log = _both_ways(net, net._L.reshape(-1), seeds)
    _assert_same_landscape(lin, log, net.params.tolerance)


def test_a_moved_goal_renumbers_positions_and_keeps_the_landscape():
    """Phase 0 numbers the cells of a landscape that leant on the old goal in the order the
    invalidation spread, so the positions are renumbered in pass order before refining
    (on this map 61% of the pass's steps jump more than _NEAR positions); the result is
    still the log domain's, and a fresh network's."""
    blocked, start, goal = random_map(np.random.default_rng(3), 256, 256)
    net = Network(GridMap.from_array(blocked), goal, start)
    net.converge()
    path = net.plan_path().path
    net.set_goal(path[len(path) // 2])
    seeds = np.unique(np.concatenate(net._pending))
    lin, log = _both_ways(net, net._L.reshape(-1), seeds)
    _assert_same_landscape(lin, log, net.params.tolerance)
    net.converge()
    fresh = Network(GridMap.from_array(blocked), net.goal, start)
    fresh.converge()
    _assert_same_landscape(net._L.reshape(-1), fresh._L.reshape(-1), net.params.tolerance)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 60), st.floats(0.0, 1.0))
def test_relayout_gathers_every_row_in_pass_order(seed, npos, ordered):
    rng = np.random.default_rng(seed)
    n_cells = npos + int(rng.integers(0, 10))
    sentinel = n_cells  # the position arrays have N + 1 rows, the last one the sentinel
    norder = int(round(ordered * npos))
    order = np.zeros(n_cells, np.int32)
    order[:norder] = rng.permutation(npos)[:norder]
    cells = rng.permutation(n_cells)[:npos].astype(np.int32)
    cellof = np.zeros(n_cells + 1, np.int32)
    cellof[:npos] = cells
    pm = rng.random(n_cells + 1)
    pk = rng.integers(-5, 1, n_cells + 1).astype(np.int32)
    pf = rng.integers(0, 256, n_cells + 1).astype(np.uint8) & ~_kernels.P_ORDER
    pf[order[:norder]] |= _kernels.P_ORDER
    nb = rng.integers(0, npos, (n_cells + 1, 8)).astype(np.uint32)
    nb[rng.random((n_cells + 1, 8)) < 0.3] = sentinel
    rank = np.full(n_cells, -1, np.int32)
    rank[cells] = np.arange(npos)
    spare = tuple(np.zeros_like(a) for a in (cellof, pm, pk, pf, nb))
    old_order = order.copy()
    _kernels._relayout(norder, npos, order, rank, cellof, pm, pk, pf, nb,
                       np.empty(n_cells, np.int32), spare)  # fmt: skip
    cellof2, pm2, pk2, pf2, nb2 = spare
    # New row t is old row src[t]: the pass order first, then the other placed positions.
    in_order = set(old_order[:norder].tolist())
    src = old_order[:norder].tolist() + [p for p in range(npos) if p not in in_order]
    new_of = {old: new for new, old in enumerate(src)}
    assert np.array_equal(order[:norder], np.arange(norder))
    for t, old in enumerate(src):
        assert (cellof2[t], pm2[t], pk2[t], pf2[t]) == (cellof[old], pm[old], pk[old], pf[old])
        assert rank[cellof2[t]] == t
        row = nb[old].tolist()
        if pf[old] & _kernels.P_LINKED:  # filled rows name the new positions
            row = [sentinel if r == sentinel else new_of[r] for r in row]
        assert nb2[t].tolist() == row
    # the sentinel: no activity, no flags
    assert (pm2[sentinel], pk2[sentinel], pf2[sentinel]) == (0.0, _kernels.ZERO_K, 0)


@pytest.mark.parametrize("in_ordered_pass", [False, True])
def test_interrupted_linear_solve_hands_back_and_resumes(in_ordered_pass):
    blocked, start, goal = random_map(np.random.default_rng(11), 40, 40)
    net = Network(GridMap.from_array(blocked), goal, start)
    whole = Network(GridMap.from_array(blocked), goal, start)
    whole.converge()
    ws = _Workspace(net.grid.n_cells)
    L = net._L.reshape(-1)
    seeds = np.unique(np.concatenate(net._pending))
    # 300 updates stop inside the ordered pass; two per free cell, inside the refinement
    budget = 300 if in_ordered_pass else 2 * int((~blocked).sum())
    _, _, n_frontier, n_refine = _solve(net, L, seeds, None, ws, max_updates=budget)
    assert (n_frontier > 0) == in_ordered_pass
    assert n_frontier > 0 or n_refine > 0
    _assert_clean(ws)
    # resume from what was handed back, as Network.converge does, and nothing else
    frontier = ws.hid[:n_frontier].astype(np.int64)
    refine = ws.fifo[:n_refine].astype(np.int64)
    _, _, n_frontier, n_refine = _solve(net, L, frontier, None, ws, refine=refine)
    assert n_frontier == 0 and n_refine == 0
    _assert_clean(ws)
    _assert_same_landscape(L, whole._L.reshape(-1), net.params.tolerance)


@pytest.mark.parametrize("seed", [3, 11, 12])
def test_the_refinement_stops_when_no_cell_is_left_to_recompute(seed):
    # Regression: the refinement made one more pass after the last that changed a cell,
    # recomputing nothing (9 ms on the 1024² converge, 2% of it). Every pass the solve
    # counts must do work: stopped one pass early, it hands back cells to refine.
    blocked, start, goal = random_map(np.random.default_rng(seed), 40, 40)
    net = Network(GridMap.from_array(blocked), goal, start)
    seeds = np.unique(np.concatenate(net._pending))
    ws = _Workspace(net.grid.n_cells)
    L = net._L.reshape(-1).copy()
    passes, _, n_frontier, n_refine = _solve(net, L, seeds, None, ws)
    assert n_frontier == 0 and n_refine == 0 and passes >= 2
    early = net._L.reshape(-1).copy()
    _, _, n_frontier, n_refine = _solve(net, early, seeds, None, ws, max_passes=passes - 1)
    assert n_frontier == 0 and n_refine > 0
    _assert_clean(ws)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_ordered_pass_adds_the_echo_of_each_rise(seed):
    # A popped cell's rise, added into a popped neighbour, raises what that neighbour feeds
    # back into the cell: (beta w)^2 ~ 2.5e-7 of it, which the pass missed and passed on
    # down every path. Without that echo the ordered pass alone left 8e-5 in L on these
    # maps (5e-4 on the 1024² converge, and one refinement pass more); with it, 1e-5.
    n = 160
    blocked = np.random.default_rng(seed).random((n, n)) < 0.2
    blocked[0, 0] = blocked[-1, -1] = False
    grid = GridMap.from_array(blocked)
    full = Network(grid, (n - 1, n - 1), (0, 0))
    full.converge()
    one = Network(grid, (n - 1, n - 1), (0, 0))
    assert not one.converge(max_iterations=1).converged
    ref, L = full.activity(), one.activity()
    lit = np.isfinite(ref)
    assert np.array_equal(lit, np.isfinite(L))
    assert np.abs(L[lit] - ref[lit]).max() < 2e-5


@numba.njit
def _round_trip(v):
    out = np.empty_like(v)
    ms = np.empty_like(v)
    for t in range(v.shape[0]):
        m, k = _kernels._to_lin(v[t])
        ms[t] = m
        out[t] = _kernels._to_log(m, k)
    return out, ms


@settings(max_examples=200, deadline=None)
@given(st.floats(min_value=-1e7, max_value=0.0))
def test_linear_form_round_trip(v):
    edge = 512 * math.log(2.0)
    vs = np.array([v, -edge, -2 * edge, np.nextafter(-edge, 0.0), np.nextafter(-edge, -1.0)])
    back, m = _round_trip(vs)
    assert np.all((m >= 1.0) & (m < 2.0**512))
    assert np.all(np.abs(back - vs) <= 4 * np.spacing(np.maximum(np.abs(vs), edge)))
    back, m = _round_trip(np.array([-np.inf]))
    assert back[0] == -np.inf and m[0] == 0.0


@numba.njit
def _keys(m, k):
    out = np.empty_like(m)
    for t in range(m.shape[0]):
        out[t] = _kernels._key_lin(m[t], k[t])
    return out


@settings(max_examples=200, deadline=None)
@given(st.floats(min_value=0.0, max_value=511.999), st.floats(0.0, 1.0), st.integers(-9, 0))
def test_heap_keys_order_cells_as_their_activity_does(e, de, k):
    # the ordered pass's keys: within 0.06 below the log-activity, and never out of order
    m = np.array([2.0**e, 2.0 ** min(e + de, 511.999), 1.0, 2.0**512 * (1 - 2**-52)])
    ks = np.full(4, k, np.int64)
    key = _keys(m, ks)
    exact = np.log(m) + k * _kernels._LIN_LOG
    assert np.all((key <= exact + 1e-9 * np.abs(exact)) & (key >= exact - 0.06))
    assert key[1] >= key[0]
    # across a block edge, up to rounding
    assert _keys(np.array([1.0]), np.array([k + 1]))[0] >= key[3] - 1e-12 * abs(key[3])


def test_replan_far_from_the_goal_converges_in_a_few_passes():
    # Regression: converting a cell with |L| > ~5000 into the linear form carries more
    # relative error than the 1e-12 tolerance. In a warm start those phantom changes spread
    # up the corridor in the order they spread, one cell per pass (a 511² maze took
    # thousands of passes; this map took more than 50).
    blocked = serpentine(60, 200)  # one corridor of 11,999 cells; L reaches about -91,700
    goal, start = (0, 0), (0, 118)
    cut = (100, 116)
    net = Network(GridMap.from_array(blocked), goal, start)
    assert net.converge().converged
    assert net.activity()[cut[1], cut[0]] < -80_000
    net.upsert_obstacle("car", [cut])
    result = net.converge(max_iterations=50)
    assert result.converged and result.iterations <= 6
    fresh = Network(GridMap.from_array(blocked), goal, start)
    fresh.upsert_obstacle("car", [cut])
    fresh.converge()
    a, b = net.activity(), fresh.activity()
    f = np.isfinite(b)
    assert np.array_equal(f, np.isfinite(a))
    assert np.allclose(a[f], b[f], rtol=1e-14, atol=0)


def test_prediction_leaves_a_falling_cell_to_plain_gauss_seidel():
    # A cell whose support was cut upstream can sit above all its neighbours for a pass.
    # Predicting them as following it would give 0 (no neighbour above), then the plain
    # value on the next pass, and so on: it gets the plain value instead.
    net = Network(GridMap.from_rows(["...", "...", "..."]), (0, 0))
    lw = tuple(math.exp(v) for v in net._conn.log_w)
    beta = math.exp(net._consts[1])
    # x = 2**(100 - 512) around the centre, which is far above them at 2**(200 - 512)
    u, kmax = _kernels._block_sum((2.0**100,) * 8, (-1,) * 8, lw)
    s = sum(u)
    assert kmax == -1 and s == pytest.approx(sum(lw) * 2.0**100, rel=1e-15)
    assert _kernels._ahead(u, s, kmax, 2.0**200, -1, lw, beta) == (s, 0.0)  # none predicted


@pytest.mark.parametrize(
    ("params", "linear"),
    [({"gamma": 3.0}, True), ({"gamma": 170.0}, True), ({"gamma": 200.0}, False),
     ({"gamma": 300.0}, False), ({"beta": 1e-300}, False)],
)  # fmt: skip
def test_a_fall_too_steep_for_the_linear_form_is_solved_in_the_log_domain(params, linear):
    """Regression: with gamma = 300 a diagonal connection falls by 604.6 log units, more
    than the linear form's block of 512 ln 2 = 354.9 holds; the cell lit only through it,
    (2, 1) below, stayed at 0 and the vehicle at (0, 0) was cut off. With beta = 1e-300
    every step fell that far and the service answered "no valid path"."""
    grid = GridMap.from_rows(["....", ".#..", "...."])
    net = Network(grid, (3, 2), (0, 0), Params(**params))
    # The linear form holds while ln(1/beta) + 2 gamma < 512 ln 2 - 1 (gamma < 174.6).
    assert net._consts[9] == (1.0 if linear else 0.0)
    L = net._L.copy()
    for _ in range(60):
        L = reference_step(L, net._kind, None, net._conn, net.params)
    net.converge()
    np.testing.assert_array_equal(np.isneginf(net.activity()), np.isneginf(L))
    finite = np.isfinite(L)
    np.testing.assert_allclose(net.activity()[finite], L[finite], rtol=1e-12)
    assert net.plan_path().status == "arrived"


def test_prefetch_emits_the_instruction_and_leaves_the_data_alone():
    """The passes' prefetch hint (on 1-D and 2-D arrays, 32- and 64-bit indices) compiles
    to a prefetch instruction and reads nothing into the result."""

    @numba.njit
    def touch(a, b, nb, idx32):
        s = 0.0
        for t in range(idx32.shape[0]):
            _kernels._prefetch(a, np.int64(idx32[t]))
            _kernels._prefetch(b, idx32[t])
            _kernels._prefetch(nb, idx32[t])
            s += a[idx32[t]] + b[idx32[t]] + nb[idx32[t], 7]
        return s

    rng = np.random.default_rng(0)
    n = 1000
    a = rng.random(n)
    b = rng.integers(0, 100, n).astype(np.int32)
    nb = rng.integers(0, 100, (n, 8)).astype(np.uint32)
    idx = rng.permutation(n).astype(np.int32)
    before = (a.copy(), b.copy(), nb.copy())
    assert touch(a, b, nb, idx) == pytest.approx(float(a.sum() + b.sum() + nb[:, 7].sum()))
    for x, y in zip((a, b, nb), before, strict=True):
        np.testing.assert_array_equal(x, y)
    asm = touch.inspect_asm(touch.signatures[0])
    assert asm.count("prefetch") >= 3
