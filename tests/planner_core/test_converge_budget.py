"""converge() with a time budget: it works in chunks, and each chunk must make progress."""

import numpy as np
import pytest

import planner_core.network as network_module
from planner_core import GridMap, Network, Params


def _random_map(n, seed):
    rng = np.random.default_rng(seed)
    blocked = rng.random((n, n)) < 0.2
    blocked[:2, :2] = blocked[-2:, -2:] = False
    return GridMap.from_array(blocked)


def _assert_same_as_a_fresh_converge(net):
    """``net`` holds the fixed point a fresh network of the same map and goal reaches."""
    reference = Network(net.grid, goal=net.goal, start=net.position, params=net.params)
    reference.converge()
    a, b = reference.activity(), net.activity()
    fin = np.isfinite(a)
    assert np.array_equal(fin, np.isfinite(b))
    assert np.abs(a[fin] - b[fin]).max() < 1e-8


@pytest.mark.parametrize(
    ("size", "seed", "chunk"), [(120, 3, 1000), (50, 0, 100), (50, 1, 100), (50, 2, 100)]
)
def test_budgeted_converge_in_small_chunks_reaches_the_same_fixed_point(
    monkeypatch, size, seed, chunk
):
    # A spent budget (0 s) makes every call one minimum-size chunk. Regressions:
    # * a chunk that ended inside the first ordered pass handed back every cell reached
    #   so far; each following chunk redid them and never got further (120²);
    # * an interrupted run's frontier is resumed as seeds, and phase 0 visits each with its
    #   8 neighbours. Those visits counted against the chunk, so once 9x the frontier
    #   exceeded it the ordered pass popped nothing and handed the same frontier back: a
    #   livelock (50², found by a stress run with 200-update chunks; the real minimum
    #   chunk, 20,000 updates, is a wavefront of ~2,200 cells).
    grid = _random_map(size, seed=seed)
    monkeypatch.setattr(network_module, "_MIN_CHUNK", chunk)
    net = Network(grid, goal=(size - 1, size - 1), start=(0, 0))
    calls = 1
    while not net.converge(time_budget=0.0).converged:
        calls += 1
        assert calls < 5000, "no progress between chunks"
    _assert_same_as_a_fresh_converge(net)


@pytest.mark.parametrize("model", ["discrete", "shunting"])
def test_chunks_shorter_than_a_pass_go_on_where_the_last_stopped(monkeypatch, model):
    # Regression (an audit): each call refined its list from the top, so a call shorter
    # than a refinement pass never reached the cells at its end. Behind a wall the
    # shunting landscape took 3000+ calls of 2000 updates without converging (823 now);
    # in the service a map that took longer than the request budget never converged.
    n = 200
    blocked = np.zeros((n, n), bool)
    blocked[n // 2, : n - 3] = True
    grid = GridMap.from_array(blocked)
    monkeypatch.setattr(network_module, "_MIN_CHUNK", 2000)
    net = Network(grid, goal=(n - 1, n - 1), start=(0, 0), params=Params(model=model))
    calls = 1
    while not net.converge(time_budget=0.0).converged:
        calls += 1
        assert calls < 1500, "the refinement does not get through its list"
    _assert_same_as_a_fresh_converge(net)


def test_a_pass_cap_is_honoured_without_chunking():
    grid = _random_map(200, seed=5)
    net = Network(grid, goal=(199, 199), start=(0, 0))
    capped = net.converge(max_iterations=2)
    assert capped.iterations == 2 and not capped.converged
    assert net.converge().converged


def test_a_cap_of_zero_passes_makes_none():
    # Regression: the solver's first call made its ordered pass whatever the cap.
    grid = _random_map(40, seed=5)
    net = Network(grid, goal=(39, 39), start=(0, 0))
    before = net.activity()
    res = net.converge(max_iterations=0)
    assert (res.iterations, res.converged, res.updates) == (0, False, 0)
    np.testing.assert_array_equal(net.activity(), before)
    assert net.converge().converged


@pytest.mark.parametrize("model", ["discrete", "shunting"])
def test_a_one_pass_cap_still_makes_progress_on_every_call(model):
    # Regression: a call resumed with only cells to refine counted the ordered pass it did
    # not make, so with max_iterations=1 it refined nothing and handed everything back:
    # every later call stalled and the landscape never converged.
    grid = _random_map(60, seed=7)
    params = Params(model=model)
    net = Network(grid, goal=(59, 59), start=(0, 0), params=params)
    calls = 0
    while not net.converge(max_iterations=1).converged:
        calls += 1
        assert calls < 500, "no progress between one-pass calls"
    _assert_same_as_a_fresh_converge(net)


@pytest.mark.parametrize("budget", [0.0, 1e-4])
def test_spent_budget_returns_unconverged_and_resumes(budget):
    grid = _random_map(200, seed=4)
    net = Network(grid, goal=(199, 199), start=(0, 0))
    first = net.converge(time_budget=budget)
    # One ordered pass always completes, so the vehicle already has a gradient.
    assert first.iterations >= 1
    rest = net.converge()
    assert rest.converged and net.converged
    _assert_same_as_a_fresh_converge(net)


def test_a_spent_budget_stops_inside_the_ordered_pass():
    # Regression: the ordered pass always ran to the end, so a 0.5 s budget on a 2000^2
    # map took seconds. One chunk of updates (plus the seeds' neighbourhood) is the most a
    # spent budget may cost, and the run then resumes to the same fixed point.
    grid = _random_map(400, seed=6)
    net = Network(grid, goal=(399, 399), start=(0, 0))
    first = net.converge(time_budget=0.0)
    assert not first.converged
    assert first.updates <= network_module._MIN_CHUNK + 100
    while not net.converge(time_budget=0.0).converged:
        pass
    _assert_same_as_a_fresh_converge(net)


def test_a_time_budget_bounds_the_real_time_iterations_of_advance():
    # Regression (an audit): advance(1, iterations=k) ran all k iterations whatever its
    # time_budget, so a service step with a large `iterations` held its session (and a
    # core) for minutes. Iterations now stop when the budget is spent, and split into
    # chunks they are the same iterations as in one call (to an ulp or so: the active set
    # is rebuilt at the start of each chunk).
    grid = _random_map(300, seed=2)
    net = Network(grid, goal=(299, 299), start=(0, 0), params=Params(model="shunting"))
    (r,) = net.advance(1, 10**6, time_budget=0.0)
    assert r.iteration == 0 and not net.converged
    net.advance(1, 10**6, time_budget=0.3)
    assert 0 < net.iteration < 10**6 and not net.converged
    # Same iterations and move, chunked (a budget that never runs out) or not.
    a = Network(grid, goal=(299, 299), start=(0, 0))
    b = Network(grid, goal=(299, 299), start=(0, 0))
    ra = a.advance(3, 150, time_budget=1e9)
    rb = b.advance(3, 150)
    assert ra == rb and a.iteration == b.iteration > 150
    np.testing.assert_allclose(a.activity(), b.activity(), rtol=1e-14)


@pytest.mark.parametrize("call", ["converge", "step"])
def test_a_kernel_that_raises_loses_no_work(monkeypatch: pytest.MonkeyPatch, call: str) -> None:
    # Regression (an audit): the work lists were emptied before the kernel ran, so after
    # it raised (a numba TypingError) the network claimed a landscape it never computed.
    from planner_core import _kernels

    net = Network(GridMap.from_rows(["....", ".#..", "...."]), (3, 2), (0, 0))

    def fail(*args: object) -> None:
        raise MemoryError

    kernel = "solve" if call == "converge" else "jacobi"
    with monkeypatch.context() as m:
        m.setattr(_kernels, kernel, fail)
        with pytest.raises(MemoryError):
            getattr(net, call)()
    assert not net.converged
    assert net.converge().converged
    fresh = Network(GridMap.from_rows(["....", ".#..", "...."]), (3, 2), (0, 0))
    fresh.converge()
    np.testing.assert_array_equal(net.activity(), fresh.activity())
