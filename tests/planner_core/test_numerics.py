"""The converged landscape against textbook iterations of eqs. (1)-(4), and fast vs reference."""

from __future__ import annotations

import math
import zlib

import numba
import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from oracle import SQRT2, decimal_log, random_map, textbook_decimal, textbook_float64

from planner_core import GridMap, InvalidParameterError, Network, Params, _kernels
from planner_core.landscape import FREE, GOAL, OBSTACLE, Connections, reference_step

TINY = np.finfo(np.float64).tiny  # smallest normal float64


def _converged(blocked, goal, start=None, **params):
    net = Network(GridMap.from_array(blocked), goal, start, Params(**params))
    res = net.converge()
    assert res.converged and net.converged
    return net


# -- 2. textbook float64 where it does not underflow ------------------------------------


@settings(max_examples=30, deadline=None)
@given(
    st.integers(3, 20), st.integers(3, 20), st.integers(0, 2**32 - 1),
    st.sampled_from([0.0, 0.15, 0.3]), st.booleans(),
)  # fmt: skip
# A winding 18x20 map whose path runs ~60 cells: x reaches 3.5e-203 (the bound here was
# 1e-200, on the belief that such maps have at most ~40 cells of path).
@example(h=18, w=20, seed=99806, density=0.3, cc=False)
def test_log_activity_equals_float64_textbook_iteration(h, w, seed, density, cc):
    blocked, _, goal = random_map(np.random.default_rng(seed), h, w, density)
    x, _ = textbook_float64(blocked, goal, corner_cutting=cc)
    L = _converged(blocked, goal, corner_cutting=cc).activity()
    # Same support: activity > 0 where the textbook has it, and where only the log domain
    # has it, the textbook underflowed (a rare long winding path on these small maps).
    assert not (np.isneginf(L) & (x > 0)).any()
    assert (L[np.isfinite(L) & (x == 0)] < math.log(TINY)).all()
    ok = x > TINY
    np.testing.assert_allclose(np.exp(L[ok]), x[ok], rtol=1e-9, atol=0)
    assert L.max() == 0.0 and L[goal[1], goal[0]] == 0.0  # the target saturates at 1
    assert np.isneginf(L[blocked]).all()


def test_textbook_seeded_loop_with_parameter_variants():
    rng = np.random.default_rng(2024)
    for gamma, beta, E in ((3.0, 0.01, 200.0), (1.0, 0.05, 50.0), (2.0, 0.1, 10.0)):
        for _ in range(5):
            blocked, _, goal = random_map(rng, int(rng.integers(4, 16)), int(rng.integers(4, 16)))
            x, _ = textbook_float64(blocked, goal, gamma=gamma, beta=beta, E=E)
            L = _converged(blocked, goal, gamma=gamma, beta=beta, E=E).activity()
            assert np.array_equal(np.isfinite(L), x > 0)
            ok = x > TINY
            np.testing.assert_allclose(np.exp(L[ok]), x[ok], rtol=1e-9, atol=0)


# -- 2. the long corridor: float64 underflows, the log domain does not --------------------


def _corridor_reference(blocked, goal):
    ref = textbook_decimal(blocked, goal, digits=40, rel_tol="1e-30")
    return np.array([[-math.inf if v is None or v == 0 else decimal_log(v) for v in row]
                     for row in ref])  # fmt: skip


def test_long_corridor_matches_high_precision_reference():
    blocked = np.zeros((1, 400), dtype=bool)
    goal = (0, 0)
    plain, _ = textbook_float64(blocked, goal)
    # The point of the test: plain float64 underflows to exactly 0 beyond ~90-100 cells.
    first_zero = int(np.argmax(plain[0] == 0.0))
    assert 85 <= first_zero <= 110, first_zero
    assert (plain[0, first_zero:] == 0.0).all()
    ref = _corridor_reference(blocked, goal)
    assert np.isfinite(ref).all() and ref[0, -1] < -3000  # ~1e-1320
    L = _converged(blocked, goal).activity()
    assert np.isfinite(L).all()
    err = np.abs(L - ref)
    # Relative 1e-9 on the activity = absolute 1e-9 on its log, at every cell.
    assert err.max() <= 1e-9, (
        f"max |dlog| {err.max():.3e} at x={int(err.argmax())}; "
        f"at x=100: {err[0, 100]:.2e}, x=200: {err[0, 200]:.2e}, x=399: {err[0, 399]:.2e}"
    )


def test_long_corridor_tight_tolerance_and_jacobi_match_reference():
    """The same corridor with a tighter tolerance, and by synchronous steps to stationarity."""
    blocked = np.zeros((1, 400), dtype=bool)
    ref = _corridor_reference(blocked, (0, 0))
    L = _converged(blocked, (0, 0), tolerance=1e-13).activity()
    assert np.abs(L - ref).max() <= 1e-9
    net = Network(GridMap.from_array(blocked), (0, 0))
    while not net.converged:
        net.step(500)
    assert np.abs(net.activity() - ref).max() <= 1e-9
    # The log activity falls by ln(1/beta) + gamma per cell far from the goal.
    slope = np.diff(L[0, 100:300])
    np.testing.assert_allclose(slope, -(math.log(100.0) + 3.0), atol=1e-6)


def test_wide_corridor_with_diagonals_matches_high_precision_reference():
    blocked = np.zeros((3, 220), dtype=bool)
    blocked[0, 40] = blocked[2, 90] = blocked[1, 150] = True
    blocked[0, 151] = True  # with (1, 150): only the row-2 way is left there
    goal = (0, 1)
    ref = _corridor_reference(blocked, goal)
    plain, _ = textbook_float64(blocked, goal)
    assert (plain[:, 120:] == 0).all() and np.isfinite(ref[:, 120:][~blocked[:, 120:]]).all()
    L = _converged(blocked, goal, tolerance=1e-13).activity()
    assert np.array_equal(np.isfinite(L), np.isfinite(ref))
    f = np.isfinite(ref)
    assert np.abs(L[f] - ref[f]).max() <= 1e-9


# -- 2. shunting model: equilibrium residual and negative obstacles ------------------------


def _shunting_residual(net, blocked, goal, corner_cutting):
    """Max relative residual of x_i = B e_i / (A + e_i) over free cells, linear domain."""
    p = net.params
    x = np.exp(net.activity())
    h, w = blocked.shape
    worst = 0.0
    for y in range(h):
        for xx in range(w):
            if blocked[y, xx]:
                continue
            e = p.e_input if (xx, y) == goal else 0.0
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    nx, ny = xx + dx, y + dy
                    if (dx == 0 and dy == 0) or not (0 <= nx < w and 0 <= ny < h):
                        continue
                    if dx and dy and not corner_cutting and blocked[y, nx] and blocked[ny, xx]:
                        continue
                    if not blocked[ny, nx]:
                        e += p.weight_scale / (SQRT2 if dx and dy else 1.0) * x[ny, nx]
            eq = p.B * e / (p.A + e)
            if eq == 0.0:
                assert x[y, xx] == 0.0
                continue
            worst = max(worst, abs(x[y, xx] - eq) / eq)
    return worst


@settings(max_examples=20, deadline=None)
@given(st.integers(3, 18), st.integers(3, 18), st.integers(0, 2**32 - 1), st.booleans())
def test_shunting_fixed_point_is_equilibrium(h, w, seed, cc):
    blocked, _, goal = random_map(np.random.default_rng(seed), h, w, 0.25)
    net = _converged(blocked, goal, model="shunting", corner_cutting=cc)
    assert _shunting_residual(net, blocked, goal, cc) <= 1e-8
    v = net.values()
    assert (v[blocked] < 0).all(), "shunting obstacles must hold negative activity"
    assert (v[~blocked] >= 0).all()
    assert v.max() == pytest.approx(v[goal[1], goal[0]])
    assert 0 < v[goal[1], goal[0]] < net.params.B


@pytest.mark.parametrize(
    "extra",
    [{}, {"corner_cutting": True}, {"radius": 2.3}, {"safety_margin": 1, "safety_mode": "soft"}],
    ids=["r8", "cut", "r2.3", "soft"],
)
def test_shunting_passes_take_in_the_feedback_of_lower_neighbours(extra):
    """The shunting model's activity falls only by a factor of a few per cell, so the
    neighbours below a cell feed back a large share of its input, which a plain
    Gauss-Seidel pass in decreasing order leaves a pass behind: on this 120² map that took
    44-83 passes (and 213 on a 512² one). With those neighbours predicted, 26-37; the fixed
    point is still the reference iteration's."""
    blocked = np.random.default_rng(120).random((120, 120)) < 0.2
    blocked[0, 0] = blocked[119, 119] = False
    params = Params(model="shunting", **extra)
    net = Network(GridMap.from_array(blocked), (119, 119), (0, 0), params)
    res = net.converge()
    assert res.converged and res.iterations <= 42, res
    pen = None if net._pen is None else net._pen.astype(np.float64)
    got = net.activity()
    ref = _reference_converge(got, net._kind.copy(), params, pen=pen)
    assert np.array_equal(np.isneginf(got), np.isneginf(ref))
    f = np.isfinite(ref)
    assert np.abs(got[f] - ref[f]).max() <= 1e-9  # log units: relative in x (seen: 4e-11)


def test_discrete_values_are_linear_activity_and_obstacles_zero():
    blocked, _, goal = random_map(np.random.default_rng(3), 12, 12)
    net = _converged(blocked, goal)
    v = net.values()
    assert (v[blocked] == 0).all()
    np.testing.assert_array_equal(v, np.exp(net.activity()))


# -- 3. fast kernels vs the reference step ------------------------------------------------


def _kind(net):
    kind = np.where(net.blocked_now() | net.virtual(), OBSTACLE, FREE).astype(np.uint8)
    gx, gy = net.goal
    kind[gy, gx] = GOAL
    return kind


def _reference_converge(L, kind, params, cap=50_000, pen=None):
    conn = Connections.build(params)
    for _ in range(cap):
        new = reference_step(L, kind, pen, conn, params)
        fin = np.isfinite(new)
        # Settled: every change within rounding, a few ulp of the value (at |L| ~ 900 the
        # iteration can cycle by one ulp, 5.7e-14, for good).
        if np.array_equal(fin, np.isfinite(L)) and (
            not fin.any()
            or (np.abs(new[fin] - L[fin]) <= np.maximum(1e-14, 4 * np.spacing(-L[fin]))).all()
        ):
            return new
        L = new
    raise AssertionError("the reference iteration did not settle")


RADII = [math.sqrt(2.0), 1.0, 2.3]


@pytest.mark.parametrize("model", ["discrete", "shunting"])
@pytest.mark.parametrize("radius", RADII, ids=["r8", "r4", "r2.3"])
@pytest.mark.parametrize("cc", [False, True], ids=["nocut", "cut"])
def test_converge_equals_reference_iteration(model, radius, cc):
    rng = np.random.default_rng(zlib.crc32(repr((model, radius, cc)).encode()))
    params = Params(model=model, radius=radius, corner_cutting=cc)
    for _ in range(4):
        blocked, start, goal = random_map(rng, int(rng.integers(4, 18)), int(rng.integers(4, 18)))
        net = Network(GridMap.from_array(blocked), goal, start, params)
        L0, kind = net.activity(), _kind(net)
        net.converge()
        ref = _reference_converge(L0, kind, params)
        got = net.activity()
        assert np.array_equal(np.isneginf(got), np.isneginf(ref))
        f = np.isfinite(ref)
        assert np.abs(got[f] - ref[f]).max() <= 1e-8


def _log_uniform(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0**e)


# ~10 ms an example; about one in twenty draws the linear form with a fall too steep for it.
@settings(max_examples=250, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    model=st.sampled_from(["discrete", "shunting"]),
    params=st.fixed_dictionaries(
        {},
        optional={
            "gamma": _log_uniform(1e-3, 360.0), "beta": _log_uniform(1e-300, 0.1),
            "E": _log_uniform(1.0, 1e300), "A": _log_uniform(1e-3, 1e3),
            "B": _log_uniform(1e-3, 1e3), "D": _log_uniform(1e-3, 1e3),
            "mu": _log_uniform(1e-6, 10.0), "dt": _log_uniform(1e-3, 1.0),
            "radius": st.floats(1.0, 3.0), "corner_cutting": st.booleans(),
            "safety_margin": st.integers(0, 1), "safety_mode": st.just("soft"),
            "soft_attenuation": _log_uniform(1e-3, 1e3),
        },
    ),
)  # fmt: skip
def test_converged_landscape_is_the_reference_fixed_point_across_the_parameter_range(
    seed, model, params
):
    """Regression guard for the kernels' fast forms (a fall too steep for the linear form
    left cells at 0): wherever Params accepts the parameters, the converged landscape is
    where the reference iteration settles when started from it."""
    try:
        p = Params(model=model, **params)
    except InvalidParameterError:
        assume(False)
    rng = np.random.default_rng(seed)
    blocked, start, goal = random_map(rng, int(rng.integers(3, 9)), int(rng.integers(3, 9)))
    net = Network(GridMap.from_array(blocked), goal, start, p)
    assert net.converge().converged
    # Soft-mode band cells stay free, with their attenuation (as in the test below).
    kind = net._kind.copy()
    pen = None if net._pen is None else net._pen.astype(np.float64)
    got = net.activity()
    ref = _reference_converge(got, kind, p, pen=pen)
    assert np.array_equal(np.isneginf(got), np.isneginf(ref))
    f = np.isfinite(ref)
    if f.any():
        assert np.abs(got[f] - ref[f]).max() <= 1e-8 * max(1.0, np.abs(ref[f]).max())


@pytest.mark.parametrize("model", ["discrete", "shunting"])
@pytest.mark.parametrize("cc", [False, True], ids=["nocut", "cut"])
@pytest.mark.parametrize("radius", [math.sqrt(2), 2.3], ids=["r8", "r2.3"])
def test_soft_margin_converge_and_step_equal_reference(model, cc, radius):
    # The soft margin's attenuation goes through the kernels' log-domain paths only, and
    # with long connections so does the rule that they do not cross the band.
    rng = np.random.default_rng(zlib.crc32(repr(("soft", model, cc)).encode()))
    for margin in (1, 2):
        params = Params(
            model=model, safety_margin=margin, safety_mode="soft", corner_cutting=cc,
            radius=radius,
        )  # fmt: skip
        blocked, start, goal = random_map(rng, int(rng.integers(6, 18)), int(rng.integers(6, 18)))
        net = Network(GridMap.from_array(blocked), goal, start, params)
        # soft mode: band cells stay free (net.virtual() lists them, _kind would block them)
        kind, pen = net._kind.copy(), net._pen.astype(np.float64)
        assert (pen > 0).any()
        L0 = net.activity()
        stepped = Network(GridMap.from_array(blocked), goal, start, params)
        stepped.step(7)
        ref = L0
        conn = Connections.build(params)
        for _ in range(7):
            ref = reference_step(ref, kind, pen, conn, params)
        got = stepped.activity()
        assert np.array_equal(np.isneginf(got), np.isneginf(ref))
        f = np.isfinite(ref)
        assert np.abs(got[f] - ref[f]).max() <= 1e-12
        net.converge()
        ref = _reference_converge(L0, kind, params, pen=pen)
        got = net.activity()
        assert np.array_equal(np.isneginf(got), np.isneginf(ref))
        f = np.isfinite(ref)
        assert np.abs(got[f] - ref[f]).max() <= 1e-8


@pytest.mark.parametrize("model", ["discrete", "shunting"])
@pytest.mark.parametrize("radius", RADII, ids=["r8", "r4", "r2.3"])
@pytest.mark.parametrize("tolerance", [1e-15, None], ids=["tol1e-15", "default-tol"])
def test_step_k_equals_k_reference_steps(model, radius, tolerance):
    rng = np.random.default_rng(zlib.crc32(repr((model, radius, tolerance)).encode()))
    extra = {} if tolerance is None else {"tolerance": tolerance}
    params = Params(model=model, radius=radius, **extra)
    conn = Connections.build(params)
    worst = 0.0
    for _ in range(8):
        blocked, start, goal = random_map(rng, int(rng.integers(4, 20)), int(rng.integers(4, 20)))
        net = Network(GridMap.from_array(blocked), goal, start, params)
        kind = _kind(net)
        net.step(int(rng.integers(0, 25)))  # from some intermediate state
        L = net.activity()
        k = int(rng.integers(1, 25))
        ran = net.step(k)
        for _ in range(ran):
            L = reference_step(L, kind, None, conn, params)
        got = net.activity()
        assert np.array_equal(np.isneginf(got), np.isneginf(L))
        f = np.isfinite(L)
        if f.any():
            worst = max(worst, float(np.abs(got[f] - L[f]).max()))
        if ran < k:  # stationary: one more reference step changes nothing beyond tolerance
            nxt = reference_step(L, kind, None, conn, params)
            assert np.array_equal(np.isfinite(nxt), f)
            assert np.abs(nxt[f] - L[f]).max() <= 10 * params.tolerance + 1e-12
    # With a negligible tolerance the active-set Jacobi is the synchronous iteration to
    # rounding. With the default one, cells whose neighbours all changed by less than the
    # tolerance are not recomputed, so step(k) may lag the reference by about that much.
    bound = 1e-12 if tolerance is not None else 100 * params.tolerance
    assert worst <= bound, f"step(k) differs from k reference steps by {worst:.3e}"


def test_step_zero_and_negative():
    net = Network(GridMap.from_rows(["...."]), (0, 0))
    before = net.activity()
    assert net.step(0) == 0
    np.testing.assert_array_equal(net.activity(), before)
    assert not net.converged
    from planner_core import PlannerError

    with pytest.raises(PlannerError):
        net.step(-1)
    # One step: only the goal has activity (Fig. 2: everything starts at zero).
    assert net.step(1) == 1
    L = net.activity()
    assert L[0, 0] == 0.0 and np.isneginf(L[0, 1:]).all()
    assert net.step(1) == 1
    assert net.activity()[0, 1] == pytest.approx(math.log(0.01) - 3.0, abs=1e-12)


# -- the kernels' own exp ----------------------------------------------------------------


@numba.njit
def _exp_neg_many(z):
    out = np.empty_like(z)
    for t in range(z.shape[0]):
        out[t] = _kernels._exp_neg(z[t])
    return out


def test_kernel_exp_within_one_ulp_of_math_exp():
    z = -np.random.default_rng(7).random(200_000) * 40.0
    z = np.concatenate([z, [0.0, -0.0, -1e-300, -math.log(2) / 2, -39.999999]])
    got = _exp_neg_many(z)
    want = np.exp(z)
    assert np.all(np.abs(got - want) <= np.spacing(want))
    # below e^-40 a term is under one ulp of the 8-neighbour sum: exactly 0, as is exp(-inf)
    assert np.all(_exp_neg_many(np.array([-40.0, -41.0, -1e300, -np.inf])) == 0.0)


@settings(max_examples=200, deadline=None)
@given(st.floats(min_value=-39.99, max_value=0.0))
def test_kernel_exp_property(z):
    got = float(_exp_neg_many(np.array([z]))[0])
    assert abs(got - math.exp(z)) <= np.spacing(math.exp(z))


def test_kernel_exp_is_inlined_into_its_callers_by_llvm():
    # numba compiles _exp_neg as a function of its own (inlined by numba, its series was
    # typed again at every call site and compiling the kernels took 70% longer); the
    # 8-neighbour sums must still not pay a call per term.
    @numba.njit
    def eight(t):
        return (
            _kernels._exp_neg(t[0]) + _kernels._exp_neg(t[1]) + _kernels._exp_neg(t[2])
            + _kernels._exp_neg(t[3]) + _kernels._exp_neg(t[4]) + _kernels._exp_neg(t[5])
            + _kernels._exp_neg(t[6]) + _kernels._exp_neg(t[7])
        )  # fmt: skip

    t = np.array([0.0, -0.5, -3.0, -6.0, -7.5, -12.0, -39.0, -np.inf])
    assert eight(t) == pytest.approx(float(np.exp(t).sum()), rel=1e-15)
    ir = eight.inspect_llvm(eight.signatures[0])
    calls = [line for line in ir.splitlines() if " call " in line and "_exp_neg" in line]
    assert not calls, calls[:2]


def test_the_iteration_step_is_inlined_without_reference_counting():
    # The log-domain helpers are separate numba functions that LLVM inlines
    # (forceinline); jacobi runs them per cell, so no call may be left in its loop, and
    # neither it nor they may count references (both made step() 8-20% slower in an
    # experiment). Cached kernels cannot show their IR, so a fresh caller is compiled.
    net = Network(GridMap.from_rows(["....", ".#..", "...."]), (3, 2), params=Params())
    c, h, w = net._conn, 3, 4
    args = (
        net._kind.reshape(-1), None, w, h, c.dx, c.dy, c.log_w, c.mid_ptr, c.mid_dx,
        c.mid_dy, net._consts,
    )  # fmt: skip

    @numba.njit(_nrt=False)  # type: ignore[call-overload]
    def step_value(i, L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy, consts):
        return _kernels._step_value(i, L, kind, pen, W, H, cdx, cdy, clw, mptr, mdx, mdy,
                                    consts, None)  # fmt: skip

    L0 = net._L.reshape(-1).copy()
    net.step(1)  # from the initial state every cell is active or stays unreached
    for i in range(w * h):
        assert step_value(np.int64(i), L0, *args) == net._L.reshape(-1)[i]
    ir = step_value.inspect_llvm(step_value.signatures[0])
    # The table helpers stay out of line on purpose (the shunting branch keeps one call).
    calls = [
        line
        for line in ir.splitlines()
        if " call " in line and "_kernels" in line and "_table" not in line
    ]
    assert not calls, calls[:2]
    for kernel in (_kernels.jacobi, _kernels._step_value, _kernels._lateral8):
        assert kernel.targetoptions["_nrt"] is False


@pytest.mark.parametrize("model", ["discrete", "shunting"])
@pytest.mark.parametrize("tolerance", [1e-15, 1e-300])
def test_a_tolerance_below_the_rounding_of_the_state_still_converges(model, tolerance):
    # An audit: with the shunting model and a tolerance of 1e-15 values cycled at the
    # rounding level of L and converge() ran to its cap of a million passes (42 s, 40²).
    from planner_core import double_u

    sc = double_u()
    fine = Network(sc.grid, sc.goal, sc.start, Params(model=model, tolerance=tolerance,
                                                       max_iterations=2000))  # fmt: skip
    result = fine.converge()
    assert result.converged and result.iterations < 200
    default = Network(sc.grid, sc.goal, sc.start, Params(model=model))
    default.converge()
    got, ref = fine.activity(), default.activity()
    f = np.isfinite(ref)
    assert np.array_equal(f, np.isfinite(got))
    assert np.abs(got[f] - ref[f]).max() <= 1e-9 * np.abs(ref[f]).max()
