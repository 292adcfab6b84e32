"""Network.to_bytes / from_bytes: exact round trips and rejection of bad data."""

from __future__ import annotations

import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracle import random_map
from test_dynamic import OPS, PARAMS, apply_ops

from planner_core import (
    GridMap,
    InvalidMapError,
    Network,
    Params,
    StaleStateError,
    StateFormatError,
    _state,
)

ROOT = Path(__file__).resolve().parents[2]

EXTRA_OPS = st.lists(
    st.one_of(
        st.tuples(st.just("step"), st.integers(0, 6)),
        st.tuples(st.just("advance"), st.integers(1, 3)),
        st.tuples(st.just("tick"), st.floats(0.1, 3.0)),
    ),
    max_size=4,
)


def _apply_with_steps(net: Network, ops, now: float) -> float:
    for op in ops:
        if op[0] == "step":
            net.step(op[1])
        else:
            now = apply_ops(net, [op], now)
    return now


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 2**32 - 1), st.sampled_from(range(len(PARAMS))), OPS, EXTRA_OPS,
    st.integers(1, 4), st.booleans(),
)  # fmt: skip
def test_round_trip_is_exact_and_continues_identically(seed, pi, ops, extra, moves, with_map):
    rng = np.random.default_rng(seed)
    blocked, start, goal = random_map(rng, int(rng.integers(4, 14)), int(rng.integers(4, 14)), 0.2)
    grid = GridMap.from_array(blocked)
    net = Network(grid, goal, start, PARAMS[pi])
    now = apply_ops(net, ops)
    now = _apply_with_steps(net, extra, now)
    data = net.to_bytes(include_map=with_map)
    assert data == net.to_bytes(include_map=with_map)  # to_bytes does not change the state
    copy = Network.from_bytes(data, None if with_map else grid)
    assert copy.to_bytes(include_map=with_map) == data
    assert copy.goal == net.goal and copy.position == net.position
    assert copy.iteration == net.iteration and copy.converged == net.converged
    assert dict(copy.obstacles) == dict(net.obstacles)
    assert copy.params == net.params and copy.grid == net.grid
    np.testing.assert_array_equal(copy.activity(), net.activity())
    np.testing.assert_array_equal(copy.blocked_now(), net.blocked_now())
    np.testing.assert_array_equal(copy.virtual(), net.virtual())
    # The two continue identically: moves, TTL expiry, landscape and state bytes.
    t = now + 0.7
    assert copy.advance(moves, now=t) == net.advance(moves, now=t)
    assert copy.step(3) == net.step(3)
    np.testing.assert_array_equal(copy.activity(), net.activity())
    assert copy.plan_path() == net.plan_path()
    assert copy.to_bytes() == net.to_bytes()


def _sample_state() -> tuple[Network, bytes]:
    grid = GridMap.from_rows(["......", ".##...", "......", "...#.."])
    net = Network(grid, (5, 3), (0, 0), Params(safety_margin=1))
    net.upsert_obstacle("car", [(4, 0), (4, 1)], ttl=3.0, now=10.0)
    net.advance(2, now=10.5)
    return net, net.to_bytes()


def test_a_state_from_before_move_rule_restores_with_eq5():
    # States stored before the move_rule parameter existed have no such key.
    net, data = _sample_state()
    header, arrays = _state.unpack(data)
    del header["params"]["move_rule"]
    old = Network.from_bytes(_state.pack(header, arrays))
    assert old.params.move_rule == "activity"
    assert old.to_bytes() == data


def test_truncated_or_corrupt_bytes_raise_state_format_error():
    _, data = _sample_state()
    bad = [
        b"", b"TMP", data[:6], data[:-1], data[: len(data) // 2], b"XXXX" + data[4:],
        data[:4] + struct.pack("<H", 99) + data[6:], "not bytes", None,
    ]  # fmt: skip
    rng = np.random.default_rng(0)
    for _ in range(40):  # random single-byte corruption of the compressed body
        i = int(rng.integers(6, len(data)))
        b = bytearray(data)
        b[i] ^= int(rng.integers(1, 256))
        bad.append(bytes(b))
    for blob in bad:
        with pytest.raises(StateFormatError):
            Network.from_bytes(blob)  # type: ignore[arg-type]


@pytest.mark.parametrize("cut", [4, 5])
def test_magic_without_version_raises_state_format_error(cut):
    """b"TMPN" (or one more byte) and nothing else: the version field is missing."""
    _, data = _sample_state()
    with pytest.raises(StateFormatError):
        Network.from_bytes(data[:cut])


def test_trailing_garbage_after_the_stream_is_rejected():
    _, data = _sample_state()
    with pytest.raises(StateFormatError):
        Network.from_bytes(data + b"x")


def _rewrite(data: bytes, edit) -> bytes:
    """Decode the framing, let ``edit`` change (header, body), frame it again."""
    header, body = _state.split(data)
    return _state.join(*edit(header, body))


def test_well_formed_but_inconsistent_states_are_rejected():
    _, data = _sample_state()
    assert Network.from_bytes(_rewrite(data, lambda h, b: (h, b))).to_bytes() == data

    def drop(key):
        return lambda h, b: ({k: v for k, v in h.items() if k != key}, b)

    for edit in (drop("goal"), drop("map"), drop("params"),
                 lambda h, b: ({**h, "map": {**h["map"], "width": 7}}, b),
                 lambda h, b: (h, b[:-3])):  # fmt: skip
        with pytest.raises(StateFormatError):
            Network.from_bytes(_rewrite(data, edit))
    # Semantically impossible values are refused as corrupt state too.
    for edit in (lambda h, b: ({**h, "goal": [99, 99]}, b),
                 lambda h, b: ({**h, "obstacles": [["x", [[99, 0]], None]]}, b),
                 lambda h, b: ({**h, "source": [99, 0]}, b),
                 lambda h, b: ({**h, "source": "here"}, b),
                 lambda h, b: ({**h, "joined": [0, 99]}, b),
                 lambda h, b: ({**h, "stalled": "yes"}, b),
                 lambda h, b: ({**h, "params": {**h["params"], "beta": -1}}, b)):  # fmt: skip
        with pytest.raises(StateFormatError):
            Network.from_bytes(_rewrite(data, edit))


def test_a_header_that_passes_the_checksum_is_still_checked():
    # Regression (an audit): the checksum guards against damage, not against a state
    # written wrong. A huge map size made the restore allocate 931 GiB, an infinite
    # iteration raised OverflowError, a string expiry failed at the next step, and NaN
    # activity was restored as converged.
    _, data = _sample_state()
    meta = _state.split(data)[0]["map"]

    def header(**kw):
        return lambda h, b: ({**h, **kw}, b)

    def obstacle(expiry):
        return lambda h, b: ({**h, "obstacles": [[*h["obstacles"][0][:2], expiry]]}, b)

    cases = [
        ("L", header(map={**meta, "width": 10**6, "height": 10**6})),  # not what L holds
        ("L", header(map={**meta, "width": 3})),
        ("map", header(map={**meta, "width": 0})),
        ("map", header(map={**meta, "width": "6"})),
        ("iteration", header(iteration=float("inf"))),
        ("heading", header(heading=[5, 5])),
        ("obstacles", obstacle("x")),
    ]
    for field, edit in cases:
        with pytest.raises(StateFormatError) as info:
            Network.from_bytes(_rewrite(data, edit))
        assert info.value.field == field, (field, info.value)
    for edit in (header(iteration=-1), header(iteration=True), header(heading=[0, 0]),
                 obstacle(float("nan"))):  # fmt: skip
        with pytest.raises(StateFormatError):
            Network.from_bytes(_rewrite(data, edit))
    for bad in (np.nan, np.inf):
        head, arrays = _state.unpack(data)
        arrays["L"] = arrays["L"].copy()
        arrays["L"][0, 0] = bad
        with pytest.raises(StateFormatError) as info:
            Network.from_bytes(_state.pack(head, arrays))
        assert info.value.field == "L"
    # A goal off the map is named as the constructor names it, as corrupt state.
    with pytest.raises(StateFormatError) as info:
        Network.from_bytes(_rewrite(data, header(goal=[99, 99])))
    assert info.value.field == "goal"
    # What a restore may hold: no expiry, never expiring, no heading.
    for edit in (obstacle(None), obstacle(float("inf")), header(heading=None)):
        Network.from_bytes(_rewrite(data, edit))


def test_values_no_iteration_can_produce_are_rejected():
    # Regressions (an audit), all with a valid checksum: an infinite array size raised
    # OverflowError; activity above 1, or on an obstacle of a converged state, restored
    # as converged for good; a 0-d pending array failed in the kernel; an obstacle id 7
    # restored, and then could not be removed by its id.
    net, _ = _sample_state()
    net.upsert_obstacle("van", [(5, 0)])  # one without a time-to-live: it outlasts the clock
    net.converge()
    data = net.to_bytes()

    def edited(name, edit):
        h, a = _state.unpack(data)
        a[name] = edit(a[name].copy())
        return _state.pack(h, a)

    def above(L):
        L[0, 0] = 50.0
        return L

    def on_obstacle(L):
        L[1, 1] = -3.0  # a static obstacle
        return L

    cases = [
        ("state", _rewrite(data, lambda h, b: (
            {**h, "arrays": [[n, d, [float("inf")] if n == "L" else s] for n, d, s in h["arrays"]]},
            b))),
        ("L", edited("L", above)),
        ("L", edited("L", on_obstacle)),
        ("pending", edited("pending", lambda p: np.array(3, np.int64))),
        ("id", _rewrite(data, lambda h, b: (
            {**h, "obstacles": [[7, *h["obstacles"][0][1:]]]}, b))),
    ]  # fmt: skip
    for field, bad in cases:
        with pytest.raises(StateFormatError) as info:
            Network.from_bytes(bad)
        assert info.value.field == field, (field, info.value)
    # Activity on an obstacle is legal while it is still pending: a state saved between
    # an obstacle's arrival and the next converge.
    net.upsert_obstacle("new", [(2, 2)])
    assert not net.converged
    copy = Network.from_bytes(net.to_bytes())
    copy.converge()
    net.converge()
    np.testing.assert_array_equal(copy.activity(), net.activity())


def test_out_of_range_pending_cells_are_rejected_not_crashing():
    """A state whose pending cell indices lie outside the map must raise StateFormatError.

    Run in a subprocess: the compiled kernels do not bounds-check, so accepting such a state
    crashes the interpreter (SIGSEGV) on the next converge.
    """
    code = textwrap.dedent(
        """
        import numpy as np
        from planner_core import GridMap, Network, StateFormatError, _state
        net = Network(GridMap.from_rows(["....", "...."]), (3, 1), (0, 0))
        header, arrays = _state.unpack(net.to_bytes())
        arrays["pending"] = np.array([10**7], np.int64)
        bad = _state.pack(header, arrays)
        try:
            copy = Network.from_bytes(bad)
        except StateFormatError:
            print("rejected")
        else:
            copy.converge()
            print("accepted")
        """
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, f"crashed with return code {proc.returncode}: {proc.stderr[-500:]}"
    assert proc.stdout.strip() == "rejected"


def test_wrong_or_missing_grid_raises_state_format_error():
    net, _ = _sample_state()
    data = net.to_bytes(include_map=False)
    with pytest.raises(StateFormatError):
        Network.from_bytes(data)  # no map in the state and none given
    other = GridMap.from_rows(["......", ".#....", "......", "...#.."])
    with pytest.raises(StateFormatError):
        Network.from_bytes(data, other)
    with pytest.raises(StateFormatError):
        Network.from_bytes(net.to_bytes(), other)  # a map inside, but not this one
    with pytest.raises(InvalidMapError, match="grid must be a GridMap, got str"):
        Network.from_bytes(data, "x")  # type: ignore[arg-type]  # an AttributeError before
    shifted = GridMap.from_array(net.grid.blocked, resolution=0.5)  # same cells, other metadata
    with pytest.raises(StateFormatError):
        Network.from_bytes(data, shifted)
    ok = Network.from_bytes(data, GridMap.from_rows(net.grid.to_rows()))
    assert ok.to_bytes(include_map=False) == data


def test_a_state_from_another_solver_is_settled_again():
    # A state written before the solver changed the fixed point (session 8: the rectangle
    # rule for long connections) must not stay "converged" on a landscape this solver
    # would not reach. Simulated by a landscape off by 5 log units in one cell.
    grid = GridMap.from_rows(["......", ".##...", "......", "...#.."])
    net = Network(grid, (5, 3), (0, 0), Params(radius=2.3))
    net.converge()
    fresh = net.activity()
    header, arrays = _state.unpack(net.to_bytes())
    arrays["L"] = arrays["L"].copy()
    arrays["L"][0, 2] += 5.0
    same = Network.from_bytes(_state.pack(header, arrays))
    assert same.converged  # the same solver trusts its own state
    header["solver"] = 2  # before the corner rule changed (docs/decisions/0004)
    assert not Network.from_bytes(_state.pack(header, arrays)).converged
    del header["solver"]
    old = Network.from_bytes(_state.pack(header, arrays))
    assert not old.converged
    assert old.converge().converged
    np.testing.assert_allclose(old.activity(), fresh, rtol=1e-9)
    assert "solver" in _state.unpack(old.to_bytes())[0]


def test_a_lit_obstacle_of_an_unconverged_state_is_zeroed_and_its_neighbours_redone():
    # Before session 19 an obstacle kept its activity until the next iteration, so states
    # written between an upsert and a converge hold it. An audit crafted one whose pending
    # cells did not include the obstacle: the landscape stayed lit there for good.
    grid = GridMap.from_rows([".......", ".......", "......."])
    net = Network(grid, (6, 1), (0, 1))
    net.converge()
    old = net.activity()
    net.upsert_obstacle("car", [(3, 1)], now=0.0)
    header, arrays = _state.unpack(net.to_bytes())
    arrays["L"] = old  # as the obstacle's cell was written then
    arrays["pending"] = np.array([20], dtype=np.int64)  # a cell far from it
    restored = Network.from_bytes(_state.pack(header, arrays))
    assert restored.activity()[1, 3] == -np.inf
    restored.converge(now=0.0)
    net.converge(now=0.0)
    np.testing.assert_allclose(restored.activity(), net.activity(), rtol=1e-9)
    arrays["pending"] = np.empty(0, dtype=np.int64)  # claims to be converged
    with pytest.raises(StateFormatError, match="converged state holds activity"):
        Network.from_bytes(_state.pack(header, arrays))


def test_a_state_whose_parameters_are_now_rejected_raises_stale_state():
    grid = GridMap.from_rows(["......", "......"])
    net = Network(grid, (5, 1), (0, 0), Params(model="shunting", radius=2.3, mu=0.5))
    header, arrays = _state.unpack(net.to_bytes())
    header["params"]["mu"] = 1.0  # accepted before B * sum(w) < A was checked
    with pytest.raises(StaleStateError) as info:
        Network.from_bytes(_state.pack(header, arrays))
    assert info.value.field == "params" and "no longer accepted" in str(info.value)
    assert isinstance(info.value, StateFormatError)


def test_a_state_from_before_the_scaled_default_mu_restores_with_it():
    # Before session 8 the default mu = 1.0 was stored as 1.0, which at radius 2.3 is
    # now rejected; a state of that era (no solver number) takes the scaled default.
    grid = GridMap.from_rows(["......", "......"])
    net = Network(grid, (5, 1), (0, 0), Params(model="shunting", radius=2.3))
    net.converge()
    header, arrays = _state.unpack(net.to_bytes())
    del header["solver"]
    header["params"]["mu"] = 1.0
    old = Network.from_bytes(_state.pack(header, arrays))
    assert old.params == net.params and old.params.mu is None
    assert old.converge().converged
    np.testing.assert_allclose(old.activity(), net.activity(), rtol=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(range(len(PARAMS))))
def test_a_network_restored_before_every_real_time_move_moves_as_the_original(seed, pi):
    # As the Redis store runs a session: restored for every request. Cars come and go and
    # the goal moves while the vehicle steps 0-3 iterations a move, "unreachable" included.
    rng = np.random.default_rng(seed)
    blocked, start, goal = random_map(rng, int(rng.integers(4, 12)), int(rng.integers(4, 12)), 0.25)
    grid = GridMap.from_array(blocked)
    kept = Network(grid, goal, start, PARAMS[pi])
    free = [(int(x), int(y)) for y, x in np.argwhere(~blocked)]
    restored = kept.to_bytes(include_map=False)
    for _ in range(60):
        net = Network.from_bytes(restored, grid)
        cell, event, k = free[rng.integers(len(free))], rng.random(), int(rng.integers(4))
        for n in (kept, net):
            if event < 0.3 and cell != n.position:
                n.upsert_obstacle("car", [cell], now=0.0)
            elif event < 0.4:
                n.remove_obstacle("car")
            elif event < 0.5 and not n.blocked_now()[cell[1], cell[0]]:
                n.set_goal(cell)
        assert net.advance(1, iterations=k, now=0.0) == kept.advance(1, iterations=k, now=0.0)
        restored = net.to_bytes(include_map=False)
    assert restored == kept.to_bytes(include_map=False)
