"""Path clearance: the local ring search equals the Euclidean distance transform."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from planner_core import GridMap, Network, _kernels


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 10**6),
    width=st.integers(1, 70),
    height=st.integers(1, 70),
    density=st.sampled_from([0.0, 0.002, 0.02, 0.2, 0.6]),
    rmax=st.sampled_from([1, 3, 24]),
)
def test_nearest_blocked_matches_the_distance_transform(seed, width, height, density, rmax):
    rng = np.random.default_rng(seed)
    blocked = rng.random((height, width)) < density
    cells = rng.integers(0, width * height, 50).astype(np.int64)
    got = _kernels.nearest_blocked(blocked.reshape(-1), width, height, cells, rmax)
    if blocked.any():
        want = ndimage.distance_transform_edt(~blocked).reshape(-1)[cells]
    else:
        want = np.full(cells.size, np.inf)
    known = got >= 0
    np.testing.assert_allclose(got[known], want[known], rtol=0, atol=1e-12)
    # unknown only where the nearest obstacle is really beyond the search radius
    assert (want[~known] > rmax).all()


@settings(max_examples=100, deadline=None)
@given(
    seed=st.integers(0, 10**6),
    width=st.integers(1, 60),
    height=st.integers(1, 60),
    density=st.sampled_from([0.0, 0.001, 0.01, 0.3, 0.9, 1.0]),
)
def test_the_map_s_distance_to_blocked_matches_the_distance_transform(seed, width, height, density):
    # What the far clearance now asks instead of a whole-map transform per network.
    rng = np.random.default_rng(seed)
    blocked = rng.random((height, width)) < density
    grid = GridMap.from_array(blocked)
    ys, xs = np.indices(blocked.shape)
    got = grid._distance_to_blocked(xs.reshape(-1), ys.reshape(-1))
    if blocked.any():
        want = ndimage.distance_transform_edt(~blocked).reshape(-1)
    else:
        want = np.full(blocked.size, np.inf)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("far", [False, True], ids=["obstacle-near", "obstacle-far"])
def test_plan_path_clearance_near_and_beyond_the_local_search(far):
    """One obstacle; beyond the search radius the full transform answers (same values)."""
    n = 80
    blocked = np.zeros((n, n), dtype=bool)
    blocked[40 if far else 8, 79 if far else 12] = True  # 35+ or 3 cells off the path
    net = Network(GridMap.from_array(blocked), (70, 5), (5, 5))
    res = net.plan_path()
    xs = np.array([c[0] for c in res.path])
    ys = np.array([c[1] for c in res.path])
    edt = ndimage.distance_transform_edt(~blocked)[ys, xs]
    assert res.min_clearance == pytest.approx(edt.min())
    assert res.mean_clearance == pytest.approx(edt.mean())


@pytest.mark.parametrize("static_far", [False, True], ids=["static-near", "static-far"])
@pytest.mark.parametrize("moving_far", [False, True], ids=["moving-near", "moving-far"])
def test_plan_path_clearance_counts_moving_obstacles(static_far, moving_far):
    """Clearance is to the nearest real obstacle, static or moving, near or far."""
    n = 80
    blocked = np.zeros((n, n), dtype=bool)
    blocked[40 if static_far else 8, 79 if static_far else 12] = True
    net = Network(GridMap.from_array(blocked), (70, 5), (5, 5))
    car = [(60, 60), (61, 60)] if moving_far else [(30, 3), (31, 3)]
    net.upsert_obstacle("car", car)
    res = net.plan_path()
    real = blocked.copy()
    for x, y in car:
        real[y, x] = True
    xs = np.array([c[0] for c in res.path])
    ys = np.array([c[1] for c in res.path])
    edt = ndimage.distance_transform_edt(~real)[ys, xs]
    assert res.min_clearance == pytest.approx(edt.min())
    assert res.mean_clearance == pytest.approx(edt.mean())


def test_plan_path_clearance_without_obstacles_is_none_and_unreachable_is_the_start():
    net = Network(GridMap.from_array(np.zeros((40, 40), dtype=bool)), (35, 30), (2, 2))
    res = net.plan_path()
    assert res.status == "arrived" and res.min_clearance is None and res.mean_clearance is None
    net.upsert_obstacle("wall", [(x, 20) for x in range(40)])  # beyond the local search
    res = net.plan_path()
    assert res.status == "unreachable" and res.path == [(2, 2)]
    assert res.length == 0.0 and res.turns == 0
    assert res.min_clearance == res.mean_clearance == 18.0
    net.remove_obstacle("wall")
    assert net.plan_path().min_clearance is None
