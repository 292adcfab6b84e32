"""The planner's neural network for one vehicle, one map and one goal.

A :class:`Network` owns the whole state: the log-activity landscape, the cell inputs
(static map, moving obstacles, virtual obstacles, goal), the vehicle's position, heading
and visited flags. Changing an input marks the affected cells; :meth:`Network.step` and
:meth:`Network.converge` then continue from the current landscape. A moved goal is the
one change that leaves no old activity with any support (the goal is the model's only
positive input), so :meth:`Network.converge` rebuilds the landscape from the new goal,
at the cost of a converge from scratch, while :meth:`Network.step` lets the old activity
decay as eq. (1) does.

Example
-------
>>> from planner_core import GridMap, Network
>>> grid = GridMap.from_rows(["....", ".##.", "...."])
>>> net = Network(grid, goal=(3, 2), start=(0, 0))
>>> net.plan_path().path
[(0, 0), (0, 1), (1, 2), (2, 2), (3, 2)]
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

from . import _kernels, _state
from ._values import int_pair, is_finite, is_int, is_number
from .enlargement import Margin, band_window, escape_limit, escape_path
from .errors import (
    GoalOccupiedError,
    GoalOutsideMapError,
    InvalidMapError,
    InvalidParameterError,
    PlannerError,
    StaleStateError,
    StartOccupiedError,
    StartOutsideMapError,
    StateFormatError,
    shown,
)
from .grid import GridMap
from .landscape import (
    BAND,
    FREE,
    GOAL,
    OBSTACLE,
    Connections,
    model_constants,
    obstacle_values,
)
from .navigation import (
    PathResult,
    Status,
    StepResult,
    allowed_moves,
    choose_move,
    step_metrics,
)
from .obstacles import DynamicObstacle, ObstacleSet
from .params import MAX_COUNT, Params

__all__ = ["ConvergeResult", "Network"]

Cell = tuple[int, int]

# A cell whose value falls by more than this (log units) is rebuilt from its neighbours
# rather than left to decay geometrically; see planner_core._kernels.solve.
_DROP_TOL = 0.5
# Chebyshev radius of the local clearance search before falling back to a full transform.
_CLEARANCE_SEARCH = 24
# A budgeted converge sizes its kernel calls from the measured update rate (cell updates
# per second), starting from a conservative guess; a call never does less than this.
_START_RATE = 500_000.0
_MIN_CHUNK = 20_000
_NO_LIMIT = 1 << 62
# Shared by every empty list of cells (none is ever written to: it has no elements).
_NO_CELLS = np.empty(0, np.int64)
_BLANK_SCAN = 64  # cells of the map per seed: see Network._seeds
_TILE = 64  # side of the tiles whose changed cells share one refreshed window
# Written into every state. Bumped when the fixed point a landscape converges to can
# change for the same inputs. 2: a long connection needs its whole rectangle free, and
# the log domain runs where the linear form cannot hold the activity. 3: a diagonal is
# cut only between two blocked orthogonal cells (docs/decisions/0004). 4: soft mode's
# attenuation grows with the square of the depth into the band. 5: in soft mode a long
# connection does not cross the band. A state from another solver is re-settled from its
# landscape on the next converge.
_SOLVER = 5


@dataclass(frozen=True)
class ConvergeResult:
    """Outcome of :meth:`Network.converge`: iterations (Gauss-Seidel passes) and time."""

    iterations: int
    converged: bool
    seconds: float
    updates: int = 0


class _Workspace:
    """Scratch arrays of the kernels, kept between calls (all-zero / -1 when idle)."""

    def __init__(self, n: int) -> None:
        self.flags = np.zeros(n, np.uint8)
        self.pos = np.full(n, -1, np.int32)
        # Heap keys only order the ordered pass: float32 rounding (4e-3 log units at 4096²)
        # can swap two nearly equal cells, which phase 2 corrects anyway.
        self.hkey = np.empty(n, np.float32)
        self.hid = np.empty(n, np.int32)
        self.order = np.empty(n, np.int32)
        self.fifo = np.empty(n, np.int32)
        self.rank = np.full(n, -1, np.int32)  # cell -> position in the linear form


class _Positions:
    """Scratch of the linear form, by position (the last row: a sentinel), 53 B/cell, and
    49 B/cell more reserved for renumbering the positions (``spare``).

    Allocated for one converge call and dropped after it, unlike :class:`_Workspace`: a
    session store keeps many networks alive. Left uninitialised, so the OS maps the pages
    as the solve first touches them and a small warm start costs little of it.
    """

    def __init__(self, n: int) -> None:
        self.cellof = np.empty(n + 1, np.int32)
        self.pm = np.empty(n + 1, np.float64)
        self.pk = np.empty(n + 1, np.int32)
        self.pf = np.empty(n + 1, np.uint8)
        self.nb = np.empty((n + 1, 8), np.uint32)
        self.pv = np.empty(n + 1, np.float32)
        # Rows to renumber the positions through (_kernels._relayout); their pages are
        # mapped only if that happens (a large region invalidated and rebuilt the other
        # way round, as when a door closes: 49 B/cell more).
        self.spare = (
            np.empty(n + 1, np.int32), np.empty(n + 1, np.float64), np.empty(n + 1, np.int32),
            np.empty(n + 1, np.uint8), np.empty((n + 1, 8), np.uint32),
        )  # fmt: skip


class Network:
    """One vehicle's neural-dynamics planner (Luo et al., eqs. (1)-(5), Figs. 2-4).

    Parameters
    ----------
    grid : GridMap
        The static map.
    goal : (int, int)
        Target cell ``(x, y)``; it receives the input ``+E``.
    start : (int, int), optional
        The vehicle's cell. Without it the network only plans paths (:meth:`plan_path`).
    params : Params or mapping, optional
        Model parameters; the paper's by default. A mapping goes through
        :meth:`Params.from_dict`.
    now : float, optional
        Checked like the other mutators' ``now``; a new network has no moving obstacles,
        so nothing can expire yet and the value is not used.

    Raises
    ------
    GoalOutsideMapError, GoalOccupiedError, StartOutsideMapError, StartOccupiedError
    InvalidParameterError
        A margin in metres on a map without resolution.
    """

    def __init__(
        self,
        grid: GridMap,
        goal: Cell,
        start: Cell | None = None,
        params: Params | Mapping[str, Any] | None = None,
        *,
        now: float | None = None,
    ) -> None:
        if not isinstance(grid, GridMap):
            raise InvalidMapError(
                f"grid must be a GridMap, got {type(grid).__name__}", field="grid", value=None
            )
        if params is None:
            params = Params()
        elif isinstance(params, Mapping):
            params = Params.from_dict(params)
        elif not isinstance(params, Params):
            raise InvalidParameterError(
                f"params must be a Params or a mapping, got {type(params).__name__}",
                field="params", value=None,
            )  # fmt: skip
        self._grid = grid
        self._params = params
        self._conn = Connections.build(self._params)
        self._consts = model_constants(self._params, self._conn)
        # None selects the kernels compiled for the plain 8-neighbour table (_kernels)
        self._table = None if self._consts[8] >= 0.0 else self._conn.dx
        self._margin = Margin.from_params(self._params, grid.resolution)
        h, w = grid.shape
        self._goal = self._check_cell(goal, "goal", GoalOutsideMapError, GoalOccupiedError)
        self._position: Cell | None = None
        if start is not None:
            self._position = self._check_cell(
                start, "start", StartOutsideMapError, StartOccupiedError
            )
        self._obstacles = ObstacleSet(w, h)
        self._real = np.array(grid.blocked, dtype=bool)
        self._L = np.full((h, w), -np.inf)
        self._visited = np.zeros((h, w), dtype=bool)
        self._heading: Cell | None = None
        self._iteration = 0
        self._kind = np.where(self._real, OBSTACLE, FREE).astype(np.uint8)
        self._depth: NDArray[np.float32] | None = None
        if self._margin.active:
            self._depth = self._margin.depth(self._real).astype(np.float32)
        soft = self._params.safety_mode == "soft" and self._depth is not None
        # Soft mode's attenuation of each cell (log units); None, and compiled out of the
        # kernels, otherwise.
        self._pen = np.zeros((h, w), dtype=np.float32) if soft else None
        self._exempt: frozenset[Cell] = frozenset()
        # Cells whose inputs changed (seeds), and cells an interrupted converge placed but
        # had not finished refining; both empty when the landscape is at its fixed point.
        self._pending: list[NDArray[np.int64]] = []
        self._refine: list[NDArray[np.int64]] = []
        # The cell whose target input the landscape is built from (None: none, after a
        # converge with the goal covered; or not known, in a state stored before session
        # 13); see _drop_lost_source.
        self._source: Cell | None = None
        self._ws: _Workspace | None = None
        # Counts the refreshes that blocked or freed a cell; the cached regions activity can
        # cross (see _joins_goal) hold for one count.
        self._blocked_changes = 0
        self._regions: tuple[int, NDArray[np.int32]] | None = None
        # True when no cell the last iteration newly reached connects to one not reached,
        # and no input changed since: then no iteration reaches a new cell (a cell is first
        # reached from a neighbour reached one iteration before).
        self._stalled = False
        # The goal the last reach check (_cut_off) found the vehicle joined to; None when
        # not checked since the goal's cell changed kind or the vehicle was set elsewhere,
        # or found cut off. State, as _stalled is: a restored network answers as this one.
        self._joined: Cell | None = None
        self._update([(0, h, 0, w)])  # sets the source: the goal
        # Fig. 2: all activities start at zero; only the goal's input acts first.
        self._mark([self._goal])
        if now is not None:
            _now(now)  # checked as the other mutators check it; see the docstring

    # -- read-only views ------------------------------------------------------------------

    @property
    def grid(self) -> GridMap:
        return self._grid

    @property
    def params(self) -> Params:
        return self._params

    @property
    def goal(self) -> Cell:
        return self._goal

    @property
    def position(self) -> Cell | None:
        return self._position

    @property
    def heading(self) -> Cell | None:
        return self._heading

    @property
    def iteration(self) -> int:
        """Iterations run so far (synchronous iterations plus Gauss-Seidel passes)."""
        return self._iteration

    @property
    def converged(self) -> bool:
        """True when no input changed since the landscape last reached its fixed point."""
        return not self._pending and not self._refine

    @property
    def obstacles(self) -> Mapping[str, DynamicObstacle]:
        """The moving obstacles by id: a read-only view (change them through the network's
        methods, which keep the landscape in step)."""
        return self._obstacles.view()

    @property
    def obstacle_cells(self) -> int:
        """The cells of all moving obstacles together, an obstacle without any counted as
        one (see :meth:`update_obstacles`' ``max_cells``)."""
        return self._obstacles.size

    def activity(self) -> NDArray[np.float64]:
        """Log-activity, shape (height, width); ``-inf`` where the activity is 0."""
        return self._L.copy()

    def values(self) -> NDArray[np.float64]:
        """Linear activity, shape (height, width). Underflows to 0 far from the goal; in
        the shunting model obstacle cells hold their negative equilibrium value."""
        out = np.exp(self._L)
        if self._params.model == "shunting":
            out += obstacle_values(self._L, self._kind, self._conn, self._params)
        return np.asarray(out, dtype=np.float64)

    def blocked_now(self) -> NDArray[np.bool_]:
        """Static and moving obstacles, shape (height, width)."""
        return self._real.copy()

    def virtual(self) -> NDArray[np.bool_]:
        """Virtual obstacles (the margin band minus exempted cells), shape (height, width)."""
        if self._depth is None:
            return np.zeros(self._real.shape, dtype=bool)
        band = (self._depth > 0) & ~self._real
        keep = set(self._exempt) | {self._goal}
        if self._position is not None:
            keep.add(self._position)
        for x, y in keep:
            band[y, x] = False
        return np.asarray(band, dtype=bool)

    def visited(self) -> NDArray[np.bool_]:
        """Visited flags of the navigation algorithm (Fig. 4), shape (height, width)."""
        return self._visited.copy()

    # -- inputs ---------------------------------------------------------------------------

    def upsert_obstacle(
        self, oid: str, cells: Iterable[Cell], ttl: float | None = None, *, now: float | None = None
    ) -> None:
        """Create or move the moving obstacle ``oid`` to ``cells``; cells it left are restored.

        Raises
        ------
        OutOfBoundsError
            A cell outside the map (``field="cells[i]"``).
        """
        changed = self._obstacles.upsert(oid, cells, ttl, _now(now))
        self._obstacles_changed(changed)

    def update_obstacles(
        self,
        upsert: Iterable[tuple[str, Iterable[Cell], float | None]] = (),
        remove: Iterable[str] = (),
        *,
        clear: bool = False,
        now: float | None = None,
        max_cells: int | None = None,
    ) -> list[str]:
        """Change several moving obstacles at once, all of it or none.

        Every obstacle is cleared first (``clear``), then the ids ``remove`` are removed,
        then each ``(id, cells, ttl)`` of ``upsert`` is created or moved, as
        :meth:`upsert_obstacle` would. When any input is refused, nothing has changed.
        ``max_cells`` bounds :attr:`obstacle_cells` after the change.

        Returns
        -------
        list of str
            The ids of ``remove`` that named no obstacle.

        Raises
        ------
        OutOfBoundsError
            A cell outside the map (``field="upsert[i].cells[j]"``).
        InvalidParameterError
            An id that is no non-empty string (``"upsert[i].id"``, ``"remove[i]"``), a
            time-to-live that is no number of seconds > 0 (``"upsert[i].ttl"``), a cell
            covered by more obstacles than a cell can count (65,535), or more than
            ``max_cells`` cells (``"upsert"``; the value is the count it would reach).
        """
        changed, missing = self._obstacles.update(
            upsert, remove, clear=_flag(clear, "clear"), now=_now(now), max_size=max_cells
        )
        self._obstacles_changed(changed)
        return missing

    def remove_obstacle(self, oid: str) -> bool:
        """Remove ``oid``; False when there was no such obstacle."""
        restored = self._obstacles.remove(oid)
        if restored is None:
            return False
        self._obstacles_changed(restored)
        return True

    def clear_obstacles(self) -> None:
        """Remove every moving obstacle."""
        self._obstacles_changed(self._obstacles.clear())

    def expire(self, now: float | None = None) -> list[str]:
        """Remove obstacles whose time-to-live ran out; returns their ids."""
        gone, restored = self._obstacles.expire(_now(now))
        self._obstacles_changed(restored)
        return gone

    def set_goal(self, goal: Cell) -> None:
        """Move the target. Obstacles, margins and the vehicle stay; the next
        :meth:`converge` rebuilds the landscape from the new goal (the old one was its only
        source), :meth:`step` continues from the current one."""
        new = self._check_cell(goal, "goal", GoalOutsideMapError, GoalOccupiedError, dynamic=True)
        if new == self._goal:
            return
        old, self._goal = self._goal, new
        self._visited[:] = False
        self._update([], [old, new])

    def set_position(self, cell: Cell) -> None:
        """Report where the vehicle actually is (resets heading and visited flags)."""
        self._position = self._check_cell(
            cell, "position", StartOutsideMapError, StartOccupiedError, dynamic=True
        )
        self._heading = None
        self._visited[:] = False
        self._joined = None
        self._refresh_exemptions()

    # -- dynamics -------------------------------------------------------------------------

    def step(self, k: int = 1, *, now: float | None = None) -> int:
        """Run ``k`` synchronous iterations of the model (the paper's real-time mode).

        Moving obstacles whose time-to-live ran out at ``now`` (default: the clock) are
        removed first. Returns the iterations run: fewer than ``k`` when the landscape
        became stationary.
        """
        # Checked before anything expires: a refused call changes nothing.
        _check_count(k, "iterations", 0)
        self.expire(now)
        return self._step(k)

    def _step(self, k: int) -> int:
        _check_count(k, "iterations", 0)
        if k == 0 or self.converged:
            return 0
        seeds = self._seeds(self._pending + self._refine)
        active = self._with_neighbours(seeds)
        ws = self._workspace()
        c = self._conn
        h, w = self._grid.shape
        its, m, frontier = _kernels.jacobi(
            self._L.reshape(-1), self._kind.reshape(-1), self._pen_arg(), w, h,
            c.dx, c.dy, c.log_w, c.mid_ptr, c.mid_dx, c.mid_dy, self._consts,
            active, int(k), self._params.tolerance, ws.flags, self._table,
            ws.order, ws.fifo, np.empty(h * w, np.float64),
        )  # fmt: skip
        self._pending, self._refine = [], []  # only now: a kernel that raised left them
        left = ws.order[:m].astype(np.int64)
        self._iteration += int(its)
        self._stalled = its > 0 and frontier == 0
        if left.size:
            self._pending.append(left)
        else:
            self._source = self._lit_goal()
        return int(its)

    def _step_within(self, k: int, budget: float, t0: float) -> None:
        """Up to ``k`` iterations, stopping once ``budget`` seconds from ``t0`` are spent.

        Run in chunks, each sized at the rate of the last to a quarter of what is left, so
        a large ``k`` on a large map cannot hold the caller past its budget. Chunked, the
        iterations agree with one call to within an ulp or so (each chunk rebuilds the
        active set from the cells left changing).
        """
        done, chunk = 0, 1
        while done < k:
            t1 = time.perf_counter()
            left = budget - (t1 - t0)
            if left <= 0.0:
                return
            n = min(chunk, k - done)
            if self._step(n) < n:  # stationary
                return
            done += n
            per = max(time.perf_counter() - t1, 1e-9) / n
            chunk = max(1, min(2 * chunk, int(0.25 * left / per)))

    def converge(
        self,
        *,
        max_iterations: int | None = None,
        time_budget: float | None = None,
        now: float | None = None,
    ) -> ConvergeResult:
        """Iterate until the landscape is stationary.

        Stationary means no cell newly reached and no log-activity changing by more than
        ``params.tolerance`` (a relative tolerance on the activity: an absolute one would
        stop before the wave reached far cells). Only cells that can still change are
        updated (see :mod:`planner_core._kernels`).

        Parameters
        ----------
        max_iterations : int, optional
            Cap on Gauss-Seidel passes (default ``params.max_iterations``).
        time_budget : float, optional
            Seconds; when spent, returns with ``converged=False`` and the work left pending.
        now : float, optional
            Moving obstacles whose time-to-live ran out at ``now`` (default: the clock,
            ``time.time()``) are removed first.
        """
        budget = _check_budget(time_budget)
        if max_iterations is not None:
            _check_count(max_iterations, "max_iterations", 0)
        self.expire(now)
        return self._converge(max_iterations, budget)

    def _converge(self, max_iterations: int | None, time_budget: float | None) -> ConvergeResult:
        t0 = time.perf_counter()
        if max_iterations is not None:
            _check_count(max_iterations, "max_iterations", 0)
        cap = self._params.max_iterations if max_iterations is None else int(max_iterations)
        if cap == 0:  # the solver's first call always makes a pass
            return ConvergeResult(0, self.converged, time.perf_counter() - t0, 0)
        if self._pending or self._refine:
            self._drop_lost_source()
        # The refine list keeps its pass order (the kernel skips repeats): sorting it by
        # index would refine in memory order, which converges far more slowly.
        seeds, refine = self._seeds(self._pending), _ordered(self._refine)
        passes = updates = 0
        c = self._conn
        h, w = self._grid.shape
        rate = _START_RATE
        ps = None  # allocated with the first call: mapping its pages costs even unused
        while seeds.size or refine.size:
            if ps is None:
                ps = _Positions(self._grid.n_cells)
            # A restart loses the pass order, so with a budget each call is sized to fill
            # what is left of it at the update rate measured so far.
            if time_budget is None:
                chunk = _NO_LIMIT
            else:
                left = time_budget - (time.perf_counter() - t0)
                chunk = int(min(max(_MIN_CHUNK, rate * left), _NO_LIMIT))  # the kernel's int64
            ws = self._workspace()
            t1 = time.perf_counter()
            p, u, n_frontier, n_refine = _kernels.solve(
                self._L.reshape(-1), self._kind.reshape(-1), self._pen_arg(), w, h,
                c.dx, c.dy, c.log_w, c.mid_ptr, c.mid_dx, c.mid_dy, self._consts,
                seeds, refine, self._params.tolerance, _DROP_TOL, chunk, cap - passes,
                ws.flags, ws.pos, ws.hkey, ws.hid, ws.order, ws.fifo, ws.rank,
                ps.cellof, ps.pm, ps.pk, ps.pf, ps.nb, ps.pv, ps.spare, self._table,
            )  # fmt: skip
            seeds = ws.hid[:n_frontier].astype(np.int64) if n_frontier else _NO_CELLS
            refine = ws.fifo[:n_refine].astype(np.int64) if n_refine else _NO_CELLS
            # The work left is listed after each call, so a kernel that raises (a typing
            # or memory error) loses none of it.
            self._pending = [seeds] if seeds.size else []
            self._refine = [refine] if refine.size else []
            self._iteration += int(p)
            rate = max(rate, u / max(time.perf_counter() - t1, 1e-6))
            passes += int(p)
            updates += int(u)
            out_of_time = time_budget is not None and time.perf_counter() - t0 > time_budget
            if (seeds.size or refine.size) and (passes >= cap or out_of_time):
                break
        if not (seeds.size or refine.size):
            self._pending, self._refine = [], []  # also when they held only empty arrays
        self._source = self._lit_goal()
        return ConvergeResult(passes, self.converged, time.perf_counter() - t0, updates)

    # -- navigation -----------------------------------------------------------------------

    def advance(
        self,
        moves: int = 1,
        iterations: int | None = None,
        *,
        now: float | None = None,
        time_budget: float | None = None,
    ) -> list[StepResult]:
        """Move the vehicle up to ``moves`` times by eq. (5) and Fig. 4.

        Before each move the network runs ``iterations`` iterations (the paper's real-time
        mode), or converges when ``iterations`` is None. Stops early on arrival or when the
        goal is unreachable. ``time_budget`` (seconds) bounds the iterations of the whole
        call: once spent, a converge returns unconverged (after the first move's, which
        always gains a little), in the real-time mode the iterations stop, and the vehicle
        makes its remaining moves on the landscape as it is.

        Returns
        -------
        list of StepResult
            One per move attempted; ``command`` is ``L_n`` (the current cell when waiting).
        """
        if self._position is None:
            raise InvalidParameterError(
                "the network has no vehicle position", field="start", value=None
            )
        _check_count(moves, "moves", 1)
        if iterations is not None:
            _check_count(iterations, "iterations", 0)
        budget = _check_budget(time_budget)
        self.expire(now)
        t0 = time.perf_counter()
        out: list[StepResult] = []
        for i in range(moves):
            status = self._move_once(iterations, budget, t0, first=i == 0)
            assert self._position is not None
            out.append(StepResult(self._position, self._position, status, self._iteration))
            if status in (Status.ARRIVED, Status.UNREACHABLE):
                break
        return out

    def _move_once(
        self, iterations: int | None, budget: float | None, t0: float, *, first: bool
    ) -> Status:
        pos = self._position
        assert pos is not None
        if pos == self._goal:
            return Status.ARRIVED
        if iterations is None:
            left = None if budget is None else max(0.0, budget - (time.perf_counter() - t0))
            # A converge always makes some progress (a chunk even on a spent budget), which
            # the first move keeps; the later ones move on the landscape as it is (an audit:
            # 400 moves under a budget of 0 took 9x a whole converge on 200²).
            if left is None or left > 0.0 or first:
                self._converge(None, left)
        elif budget is None:
            self._step(iterations)
        else:
            self._step_within(iterations, budget, t0)
        p = self._params
        move, deadlock = choose_move(
            self._L, self._kind, pos, self._heading, self._visited,
            corner_cutting=p.corner_cutting, turn_tolerance=p.turn_tolerance,
            diagonal_penalty=p.diagonal_penalty,
        )  # fmt: skip
        if not self.converged and self._cut_off(pos, stuck=move is None):
            return Status.UNREACHABLE
        if move is not None:
            self._visited[pos[1], pos[0]] = True
            self._heading = (move[0] - pos[0], move[1] - pos[1])
            self._position = move
            self._refresh_exemptions()
            return Status.ARRIVED if move == self._goal else Status.MOVING
        if deadlock:
            # Fig. 4: every better neighbour is visited. Report it and forget the trail so
            # the next step can follow the landscape again.
            self._visited[:] = False
            return Status.DEADLOCK
        if self.converged:
            if self._L[pos[1], pos[0]] == -np.inf:
                return Status.UNREACHABLE
            return Status.DEADLOCK
        return Status.WAITING

    def plan_path(
        self,
        start: Cell | None = None,
        *,
        max_length: int | None = None,
        time_budget: float | None = None,
        now: float | None = None,
    ) -> PathResult:
        """Roll the converged landscape out from ``start`` to the goal; the vehicle stays.

        Parameters
        ----------
        start : (int, int), optional
            Default: the vehicle's position.
        max_length : int, optional
            Most cells in the path (default: the number of cells in the map); a path cut
            there before the goal has status ``moving``.
        time_budget : float, optional
            Seconds for converging first; the path is rolled out on whatever was reached.
        now : float, optional
            Moving obstacles whose time-to-live ran out at ``now`` (default: the clock)
            are removed first.
        """
        budget = _check_budget(time_budget)
        if max_length is not None:
            _check_count(max_length, "max_length", 1)
        if start is not None:  # refused before anything expires or converges
            self._check_cell(start, "start", StartOutsideMapError, StartOccupiedError)
        self.expire(now)
        conv = self._converge(None, budget)
        if start is None:
            if self._position is None:
                raise InvalidParameterError(
                    "no start and no vehicle position", field="start", value=None
                )
            start = self._position
        else:
            start = self._check_cell(
                start, "start", StartOutsideMapError, StartOccupiedError, dynamic=True
            )
        limit = self._grid.n_cells if max_length is None else max_length
        h, w = self._grid.shape
        p = self._params
        xs, ys, stuck, straight, diagonal, turns, near = _kernels.plan(
            self._L.reshape(-1), self._kind.reshape(-1), self._real.reshape(-1), w, h,
            start[1] * w + start[0], self._goal[1] * w + self._goal[0], p.corner_cutting,
            p.diagonal_penalty, p.turn_tolerance, limit, self._workspace().flags,
            _CLEARANCE_SEARCH,
        )  # fmt: skip
        path = list(zip(xs.tolist(), ys.tolist(), strict=True))
        cell = path[-1]
        reason = None
        if cell == self._goal:
            status = Status.ARRIVED
        elif (
            self.converged and self._L[start[1], start[0]] == -np.inf and (stuck or len(path) == 1)
        ):
            status = Status.UNREACHABLE
            path, xs, ys, near = [start], xs[:1], ys[:1], near[:1]
            straight = diagonal = turns = 0
            reason = self._unreachable_reason(start)
        elif not self.converged:
            status = Status.WAITING
            reason = "the landscape has not converged within the time budget"
        elif not stuck and len(path) == limit:
            status = Status.MOVING
            reason = f"the path was cut at max_length={limit} cells before the goal"
        else:
            status = Status.DEADLOCK
            reason = "the roll-out stopped before the goal"
            if len(self._conn) > 8:
                # Connections longer than a move can light a cell more than every
                # neighbour it can step to (docs/decisions/0001-numerics.md, ninth round).
                reason += (
                    f" at {cell}: no neighbour it can move to is more active, its activity "
                    f"comes over a connection longer than one step (radius "
                    f"{self._params.radius:g}); flatter weights make this likelier"
                )
        length, turns, min_c, mean_c = step_metrics(
            straight, diagonal, turns, self._clearance(xs, ys, near)
        )
        res = self._grid.resolution
        return PathResult(
            status, path, length, None if res is None else length * res, turns,
            min_c, mean_c, conv.iterations, reason,
        )  # fmt: skip

    # -- state as data --------------------------------------------------------------------

    def to_bytes(self, *, include_map: bool = True) -> bytes:
        """The whole state in a compact binary form; :meth:`from_bytes` restores it exactly.

        ``include_map=False`` leaves the static map out (a store that keeps maps once must
        then pass the same map to :meth:`from_bytes`; its digest is checked).
        """
        _flag(include_map, "include_map")
        g = self._grid
        pending, refine = _unique(self._pending), _ordered(self._refine)
        self._pending = [pending] if pending.size else []
        self._refine = [refine] if refine.size else []
        header = {
            "solver": _SOLVER,
            "params": self._params.to_dict(resolve=False),
            "goal": list(self._goal),
            "position": None if self._position is None else list(self._position),
            "heading": None if self._heading is None else list(self._heading),
            "iteration": self._iteration,
            "source": None if self._source is None else list(self._source),
            "stalled": self._stalled,
            "joined": None if self._joined is None else list(self._joined),
            "obstacles": [
                [oid, [list(c) for c in o.cells], o.expires_at]
                for oid, o in self._obstacles.items()
            ],
            "map": {"width": g.width, "height": g.height, "resolution": g.resolution,
                    "origin": list(g.origin), "digest": g.digest},
        }  # fmt: skip
        arrays = {
            "L": self._L,
            "visited": np.packbits(self._visited, axis=None),
            "pending": pending,
            "refine": refine,
        }
        if include_map:
            arrays["blocked"] = np.packbits(g.blocked, axis=None)
        return _state.pack(header, arrays)

    @classmethod
    def from_bytes(cls, data: bytes, grid: GridMap | None = None) -> Network:
        """Restore a network written by :meth:`to_bytes`.

        Raises
        ------
        StateFormatError
            Corrupt data, an unknown format version, values no network can hold (a goal
            off the map, NaN activity, ...; ``field`` names the part), or a ``grid`` that is
            not the map the state was made on.
        StaleStateError
            A state from an earlier version whose parameters are no longer accepted.
        InvalidMapError
            A ``grid`` that is no :class:`GridMap` (as the constructor says of one).
        """
        if grid is not None and not isinstance(grid, GridMap):
            raise InvalidMapError(
                f"grid must be a GridMap, got {type(grid).__name__}", field="grid", value=None
            )
        header, arrays = _state.unpack(data)
        try:
            meta = header["map"]
            h, w = meta["height"], meta["width"]
            if not (is_int(h) and is_int(w) and h > 0 and w > 0):
                raise StateFormatError(
                    f"map size {shown([w, h])} is not two positive integers",
                    field="map", value=[w, h],
                )  # fmt: skip
            # Sizes come from the arrays the state holds, so a header cannot make the
            # unpacking below allocate more than they do.
            # Kinds as to_bytes writes them: an int64 or datetime L loaded, converged, at
            # -4.6e18 (an audit). Byte order may differ: the values are compared, not bytes.
            for name, want in _STATE_DTYPES.items():
                got = arrays[name].dtype if name in arrays else want
                if (got.kind, got.itemsize) != (want.kind, want.itemsize):
                    raise StateFormatError(
                        f"{name} is stored as {got}, not {want}", field=name, value=str(got)
                    )
            L = arrays["L"]
            if L.shape != (h, w):
                raise StateFormatError("activity has the wrong shape", field="L", value=L.shape)
            for name in ("visited", "blocked"):
                if name in arrays and arrays[name].shape != ((h * w + 7) // 8,):
                    raise StateFormatError(
                        f"{name} has the wrong size", field=name, value=arrays[name].shape
                    )
            if grid is None:
                if "blocked" not in arrays:
                    raise StateFormatError(
                        "the state has no map: pass grid=", field="grid", value=None
                    )
                bits = np.unpackbits(arrays["blocked"], count=h * w).astype(bool)
                grid = GridMap.from_array(
                    bits.reshape(h, w), resolution=meta["resolution"],
                    origin=tuple(meta["origin"]),
                )  # fmt: skip
            if grid.digest != meta["digest"]:
                raise StateFormatError(
                    "grid is not the map this state was made on", field="grid", value=grid.digest
                )
            stored = dict(header["params"])
            if header.get("solver") is None and stored.get("mu") == 1.0:
                # Before session 8 mu defaulted to 1.0 and was stored so: the default now
                # scales with the radius (1.0 over the 8 neighbours, as before).
                stored["mu"] = None
            try:
                params = Params.from_dict(stored)
            except InvalidParameterError as exc:
                raise StaleStateError(
                    f"the stored parameters are no longer accepted: {exc.message}",
                    field="params", value=exc.value,
                ) from None  # fmt: skip
            pos = header["position"]
            net = cls(grid, tuple(header["goal"]), None if pos is None else tuple(pos), params)
            stored_obstacles = []
            for oid, cells, expires_at in header["obstacles"]:
                if not (expires_at is None or is_number(expires_at) and not math.isnan(expires_at)):
                    raise StateFormatError(
                        f"obstacle {shown(oid)} expires at {shown(expires_at)}, not a time",
                        field="obstacles", value=expires_at,
                    )  # fmt: skip
                stored_obstacles.append((oid, [tuple(c) for c in cells], expires_at))
            # One batch: one refresh per tile, not per obstacle (100,000 of them took 2.8 s).
            changed, _ = net._obstacles.update(stored_obstacles, batch=False, absolute=True)
            net._obstacles_changed(changed)
            net._L = L.astype(np.float64)
            net._visited = np.unpackbits(arrays["visited"], count=h * w).astype(bool).reshape(h, w)
            heading = header["heading"]
            if heading is not None:
                step = int_pair(heading)
                if step is None or step == (0, 0) or max(abs(step[0]), abs(step[1])) > 1:
                    raise StateFormatError(
                        f"heading {shown(heading)} is not a step to a neighbour",
                        field="heading", value=heading,
                    )  # fmt: skip
                net._heading = step
            iteration = header["iteration"]
            if not (is_int(iteration) and iteration >= 0):
                raise StateFormatError(
                    f"iteration {shown(iteration)} is not a count",
                    field="iteration", value=iteration,
                )  # fmt: skip
            net._iteration = int(iteration)
            # The cell the landscape was built from. States from before session 13 do not
            # name it: their next moved goal is found by the solver's phase 0 instead, to
            # the same landscape.
            net._source = _stored_cell(header, "source", int(w), int(h))
            # The real-time mode's reach (session 20; False and None before).
            net._joined = _stored_cell(header, "joined", int(w), int(h))
            stalled = header.get("stalled", False)
            if not isinstance(stalled, bool):
                raise StateFormatError(
                    f"stalled {shown(stalled)} is not a bool", field="stalled", value=stalled
                )
            net._stalled = stalled
            lists = []
            for name in ("pending", "refine"):
                cells = arrays[name].astype(np.int64)
                if cells.ndim != 1:
                    raise StateFormatError(
                        f"{name} is not a list of cells", field=name, value=cells.shape
                    )
                # The kernels index with these unchecked: refuse any outside the map.
                if cells.size and (cells.min() < 0 or cells.max() >= h * w):
                    raise StateFormatError(
                        f"{name} cells outside the map", field=name, value=int(cells.max())
                    )
                lists.append([cells] if cells.size else [])
            net._pending, net._refine = lists
            if header.get("solver") != _SOLVER:
                # Converged by another solver: every lit cell is checked again (its
                # neighbours too), so the next converge settles on this solver's point.
                net._pending.append(np.flatnonzero(np.isfinite(net._L.reshape(-1))))
            net._check_activity()
            lit = np.flatnonzero(np.isfinite(net._L) & (net._kind == OBSTACLE))
            if lit.size:
                # Not converged (checked above): written before an obstacle's activity was
                # zeroed as it appeared (session 19). Zeroed now, and seeded, so that the
                # neighbours that read it are computed again.
                net._L.reshape(-1)[lit] = -np.inf
                net._pending.append(lit)
        except StateFormatError:
            raise
        except PlannerError as exc:  # a value the constructors refuse: a goal off the map...
            raise StateFormatError(
                f"corrupt network state: {exc.message}", field=exc.field, value=exc.value
            ) from None
        except (KeyError, TypeError, ValueError, IndexError, OverflowError) as exc:
            raise StateFormatError(
                f"corrupt network state: {exc!r}", field="state", value=None
            ) from None
        return net

    # -- internals ------------------------------------------------------------------------

    def _check_activity(self) -> None:
        """Refuse a restored landscape no iteration of this network can produce.

        Activity is a number no larger than the model's bound, and once converged an
        obstacle cell holds none. A state claiming convergence is never iterated again, so
        such values would stay for good.
        """
        top = float(self._L.max())
        if math.isnan(top):
            raise StateFormatError("activity holds NaN", field="L", value=None)
        if top > math.log(self._params.upper_bound) + 1e-9:
            raise StateFormatError(
                f"log-activity {shown(top)} exceeds the model's bound", field="L", value=top
            )
        if self.converged and np.isfinite(self._L[self._kind == OBSTACLE]).any():
            raise StateFormatError(
                "a converged state holds activity on an obstacle cell", field="L", value=None
            )

    def _check_cell(
        self,
        cell: object,
        name: str,
        outside: type[PlannerError],
        occupied: type[PlannerError],
        *,
        dynamic: bool = False,
    ) -> Cell:
        pair = int_pair(cell)
        if pair is None:
            raise outside(
                f"{name} {shown(cell)} is not an (x, y) pair of integers", field=name, value=cell
            )
        x, y = pair
        h, w = self._grid.shape
        if not (0 <= x < w and 0 <= y < h):
            raise outside(
                f"{name} {shown((x, y))} is outside the {w}x{h} map", field=name, value=[x, y]
            )
        blocked = self._real if dynamic else self._grid.blocked
        if blocked[y, x]:
            raise occupied(f"{name} ({x}, {y}) is an obstacle cell", field=name, value=[x, y])
        return (x, y)

    def _mark(self, cells: Iterable[Cell]) -> None:
        w = self._grid.width
        idx = np.fromiter((y * w + x for x, y in cells), dtype=np.int64)
        if idx.size:
            self._pending.append(idx)

    def _with_neighbours(self, seeds: NDArray[np.int64]) -> NDArray[np.int64]:
        h, w = self._grid.shape
        ys, xs = np.divmod(seeds, w)
        parts = [seeds]
        for dx, dy in zip(self._conn.dx, self._conn.dy, strict=True):
            nx, ny = xs + dx, ys + dy
            ok = (nx >= 0) & (nx < w) & (ny >= 0) & (ny < h)
            parts.append(ny[ok] * w + nx[ok])
        return _unique(parts)

    def _seeds(self, parts: list[NDArray[np.int64]]) -> NDArray[np.int64]:
        """The cells of ``parts`` whose change can reach the landscape, once each.

        On a landscape with no activity anywhere (a fresh network, or one blanked for a
        moved goal), a cell other than the target stays without activity whatever its
        input became, and the wave from the target reads the inputs as they are now. A
        fresh network with a safety margin has one seed per virtual cell: 174k on a 512²
        random map, where 11 cells are reached. The map is scanned for activity only
        when there is a seed per ``_BLANK_SCAN`` cells or more, where the scan costs far
        less than the seeds would in the solver.
        """
        # Counted once each: a restored state holds no repeats, and must seed as this one.
        cells = _unique(parts)
        L = self._L.reshape(-1)
        if cells.size * _BLANK_SCAN >= L.size and not np.isfinite(L).any():
            cells = cells[self._kind.reshape(-1)[cells] == GOAL]
        return cells

    def _workspace(self) -> _Workspace:
        if self._ws is None:
            self._ws = _Workspace(self._grid.n_cells)
        return self._ws

    def _obstacles_changed(self, cells: list[Cell]) -> None:
        if not cells:
            return
        xs = np.array([c[0] for c in cells])
        ys = np.array([c[1] for c in cells])
        self._real[ys, xs] = self._grid.blocked[ys, xs] | (self._obstacles.count[ys, xs] > 0)
        r = self._margin.reach if self._depth is not None else 0
        h, w = self._grid.shape
        # A window around the cells of each tile they fall in: the rectangle spanning a
        # batch of far-apart obstacles would refresh most of the map (an audit: two cars at
        # opposite corners of a 2048² map, 214 ms against 0.6 ms one at a time).
        tile = (ys // _TILE) * (w // _TILE + 1) + xs // _TILE
        order = np.argsort(tile, kind="stable")
        starts = np.flatnonzero(np.diff(tile[order], prepend=-1))
        windows = []
        for group in np.split(order, starts[1:]):
            gy, gx = ys[group], xs[group]
            y0, y1 = max(0, int(gy.min()) - r), min(h, int(gy.max()) + r + 1)
            x0, x1 = max(0, int(gx.min()) - r), min(w, int(gx.max()) + r + 1)
            if self._depth is not None:
                self._depth[y0:y1, x0:x1] = band_window(self._real, self._margin, y0, y1, x0, x1)
            windows.append((y0, y1, x0, x1))
        self._update(windows)

    def _refresh_exemptions(self) -> None:
        self._update([])

    def _update(self, windows: list[tuple[int, int, int, int]], cells: Iterable[Cell] = ()) -> None:
        """Recompute the inputs of some windows and cells; mark the cells that changed.

        The exempted cells (vehicle, goal and their ways out of the margin) follow the
        vehicle, so they are recomputed first and every cell entering or leaving the set is
        refreshed too.
        """
        todo = set(cells)
        if self._depth is not None and self._params.safety_mode == "hard":
            new = self._compute_exempt()
            todo.update(self._exempt ^ new)
            self._exempt = new
        for window in windows:
            self._refresh_window(*window)
        if todo:
            # Every window call reads the whole exempt set, so the cells (usually around the
            # vehicle) go as one window over their bounding box when that is small.
            xs = [x for x, _ in todo]
            ys = [y for _, y in todo]
            y0, y1, x0, x1 = min(ys), max(ys) + 1, min(xs), max(xs) + 1
            if (y1 - y0) * (x1 - x0) <= 64 * len(todo):
                self._refresh_window(y0, y1, x0, x1)
            else:
                for x, y in todo:
                    self._refresh_window(y, y + 1, x, x + 1)

    def _lit_goal(self) -> Cell | None:
        """The goal, if it holds the target's input (a moving obstacle can cover it)."""
        gx, gy = self._goal
        return self._goal if self._kind[gy, gx] == GOAL else None

    def _cut_off(self, pos: Cell, *, stuck: bool) -> bool:
        """Whether the goal is out of reach of ``pos`` on a landscape not yet stationary.

        Old activity that lost its target (a moved or covered goal, a region cut off)
        decays for ever under eq. (1) and never reaches 0 in the log domain, so such a
        landscape never turns stationary, and it would lead the vehicle on or keep it
        waiting. So the reach is checked at the first move towards a goal (or after a
        new position), after a move that found it cut off, and when the vehicle has no
        move on activity; not on every move, as labelling the map costs more than the
        moves themselves once obstacles keep moving. A vehicle no activity has reached
        is told once the wave stalls. ``stuck``: the vehicle has no move.
        """
        goal = self._lit_goal()
        if goal is None:
            return True  # a moving obstacle covers the goal
        lit = self._L[pos[1], pos[0]] > -np.inf
        if goal != self._joined or (stuck and lit):
            self._joined = goal if self._joins_goal(pos, goal) else None
            return self._joined is None
        return stuck and self._stalled

    def _joins_goal(self, pos: Cell, goal: Cell) -> bool:
        """Whether activity from ``goal`` can reach the vehicle at ``pos``, or a cell it can
        move to, over the cells not blocked now.

        Labels the regions activity can cross, once per change of the blocked cells: without
        corner cutting (or with only straight connections) a connection joins cells that
        straight steps over free cells join too, and a longer one needs the cells between
        free, so the regions are the 4-connected ones; with corner cutting and diagonals,
        the 8-connected ones. The vehicle's own cell may be off them: a car on it, or
        corner cutting at radius 1, where moves take diagonals that activity does not.
        """
        if self._regions is None or self._regions[0] != self._blocked_changes:
            c = self._conn
            diagonals = bool(np.any((np.abs(c.dx) == 1) & (np.abs(c.dy) == 1)))
            rank = 2 if self._params.corner_cutting and diagonals else 1
            structure = ndimage.generate_binary_structure(2, rank)
            labels, _ = ndimage.label(self._kind != OBSTACLE, structure=structure)
            self._regions = (self._blocked_changes, labels.astype(np.int32, copy=False))
        labels = self._regions[1]
        target = labels[goal[1], goal[0]]
        moves = allowed_moves(self._kind, pos, corner_cutting=self._params.corner_cutting)
        return any(labels[y, x] == target for x, y in (pos, *moves))

    def _drop_lost_source(self) -> None:
        """Blank the landscape when the cell it was built from no longer holds the target.

        The target is the model's only positive input, and without one every activity
        decays to 0 (eq. (1) with beta * sum(w) < 1, the shunting model with
        B * sum(w) < A; both checked by Params). So a moved or covered goal leaves no old
        activity with any support, even one cell away: the solver's phase 0 would
        invalidate every reached cell one by one (850k visits on 1024², about half a
        converge). The landscape takes that value here at once and is rebuilt from the goal.
        The real-time mode (:meth:`step`) still lets the old activity decay as eq. (1) does.
        """
        if self._source is None or self._source == self._lit_goal():
            return
        self._L.fill(-np.inf)
        self._pending, self._refine = [], []
        self._stalled = False  # the wave starts again from the goal
        self._mark([self._goal])
        self._source = self._lit_goal()

    def _compute_exempt(self) -> frozenset[Cell]:
        assert self._depth is not None
        cc = self._params.corner_cutting
        limit = escape_limit(self._margin)
        keep: set[Cell] = set()
        for cell in (self._goal, self._position):
            if cell is not None:
                keep.add(cell)
                keep.update(
                    escape_path(cell, self._depth, self._real, corner_cutting=cc, limit=limit)
                )
        return frozenset(keep)

    def _refresh_window(self, y0: int, y1: int, x0: int, x1: int) -> None:
        """Recompute cell kinds (and soft penalties) in a window; mark the cells that changed."""
        real = self._real[y0:y1, x0:x1]
        kind = np.where(real, OBSTACLE, FREE).astype(np.uint8)
        if self._depth is not None and self._params.safety_mode == "hard":
            virtual = self._depth[y0:y1, x0:x1] > 0
            for x, y in self._exempt:
                if y0 <= y < y1 and x0 <= x < x1:
                    virtual[y - y0, x - x0] = False
            kind[virtual & ~real] = OBSTACLE
        gx, gy = self._goal
        if y0 <= gy < y1 and x0 <= gx < x1 and not real[gy - y0, gx - x0]:
            kind[gy - y0, gx - x0] = GOAL
        if self._pen is not None:
            assert self._depth is not None
            pen = (self._depth[y0:y1, x0:x1] * self._params.attenuation).astype(np.float32)
            kind[(pen > 0) & (kind == FREE)] = BAND
        was = self._kind[y0:y1, x0:x1]  # a view: read before the kinds are written
        changed = kind != was
        if ((kind == OBSTACLE) != (was == OBSTACLE)).any():
            self._blocked_changes += 1
        if self._pen is not None:
            changed |= pen != self._pen[y0:y1, x0:x1]
            self._pen[y0:y1, x0:x1] = pen
        L = self._L[y0:y1, x0:x1]
        # An obstacle's activity is 0 from the moment it is one (eq. (4) clips it, and the
        # kernels read none from it), not one iteration later: so a step from here is the
        # reference step of this landscape. A goal uncovered again takes back at once the
        # least its input gives it (all of it in the discrete model, where g saturates), so
        # that an obstacle passing over it between converges costs no rebuild.
        L[kind == OBSTACLE] = -np.inf
        L[(kind == GOAL) & (was == OBSTACLE)] = self._target_floor()
        if y0 <= gy < y1 and x0 <= gx < x1 and kind[gy - y0, gx - x0] != was[gy - y0, gx - x0]:
            self._joined = None
            if kind[gy - y0, gx - x0] == GOAL and self._source is None:
                # Lit again (or first) on a landscape built from no target: built from it.
                self._source = self._goal
        self._kind[y0:y1, x0:x1] = kind
        ys, xs = np.nonzero(changed)
        if ys.size:
            self._stalled = False
            self._pending.append((ys + y0).astype(np.int64) * self._grid.width + xs + x0)

    def _target_floor(self) -> float:
        """The target's log-activity from its input ``E`` alone (eq. (4), or B E / (A + E))."""
        p = self._params
        if p.model == "discrete":
            return 0.0  # E >= 1 (Params): g saturates
        return math.log(p.B * p.e_input / (p.A + p.e_input))

    def _pen_arg(self) -> NDArray[np.float32] | None:
        return None if self._pen is None else self._pen.reshape(-1)

    def _clearance(
        self, xs: NDArray[np.int64], ys: NDArray[np.int64], near: NDArray[np.float64]
    ) -> NDArray[np.float64] | None:
        """Distance from each cell (xs, ys) to the nearest real obstacle (None: none).

        ``near`` is the kernel's local search around each cell over the real obstacles,
        static and moving (-1: none within ``_CLEARANCE_SEARCH``). Only cells with none
        nearby (open maps) need the map's own search and one over the moving cells.
        """
        far = near < 0
        if far.any():
            rest = self._grid._distance_to_blocked(xs[far], ys[far])
            moving = [c for o in self._obstacles.values() for c in o.cells]
            if moving:
                dist, _ = cKDTree(np.array(moving)).query(np.column_stack([xs[far], ys[far]]))
                rest = np.minimum(rest, dist)
            near[far] = rest
            if not np.isfinite(near).any():
                return None
        return near

    def _unreachable_reason(self, start: Cell) -> str:
        gx, gy = self._goal
        if self._real[gy, gx]:  # only a moving obstacle can: the goal is checked free
            return "a moving obstacle covers the goal"
        if self._params.corner_cutting and self._params.radius < math.sqrt(2) - 1e-9:
            # The vehicle may cut a corner, but activity spreads to straight neighbours only.
            label, _ = ndimage.label(self._kind != OBSTACLE, structure=np.ones((3, 3), bool))
            if label[start[1], start[0]] == label[gy, gx]:
                return (
                    f"only diagonal steps between blocked cells join the start to the goal, "
                    f"and activity does not cross them at radius {self._params.radius:g} "
                    "(straight neighbours only); use a radius of at least sqrt(2)"
                )
        if self._depth is None or self._params.safety_mode != "hard":
            return "no free route connects the start to the goal"
        # Without corner cutting a diagonal needs one of its orthogonal cells free, which
        # joins the same two cells in two straight steps: routes are the 4-connected ones.
        cc = self._params.corner_cutting
        structure = np.ones((3, 3), bool) if cc else ndimage.generate_binary_structure(2, 1)
        label, _ = ndimage.label(~self._real, structure=structure)
        if label[start[1], start[0]] == label[self._goal[1], self._goal[0]]:
            return (
                "the safety margin closes every route to the goal (a passage narrower "
                "than the margin); use safety_mode='soft' or a smaller margin"
            )
        return "no free route connects the start to the goal"


def _unique(parts: list[NDArray[np.int64]]) -> NDArray[np.int64]:
    """Sorted distinct cells of several index arrays.

    By sort rather than ``np.unique``, whose hash-based path in numpy 2 is slower and holds
    the GIL for seconds on millions of cells (stalling the service's other requests).
    """
    if not parts:
        return _NO_CELLS
    if len(parts) == 1 and parts[0].size < 2:
        return parts[0]  # one moved cell, the common replan: no numpy call (~3 us each)
    cells = np.sort(np.concatenate(parts))
    if cells.size < 2:
        return cells
    keep = np.empty(cells.size, dtype=bool)
    keep[0] = True
    np.not_equal(cells[1:], cells[:-1], out=keep[1:])
    return cells[keep]


def _ordered(parts: list[NDArray[np.int64]]) -> NDArray[np.int64]:
    """The cells of several index arrays, in order (repeats kept)."""
    return np.concatenate(parts) if parts else _NO_CELLS


def _stored_cell(header: Mapping[str, Any], name: str, w: int, h: int) -> Cell | None:
    """A cell of a stored state's header, or None where it holds none."""
    value = header.get(name)
    if value is None:
        return None
    pair = int_pair(value)
    if pair is None or not (0 <= pair[0] < w and 0 <= pair[1] < h):
        raise StateFormatError(f"{name} is not a cell of the map", field=name, value=value)
    return pair


def _check_count(value: object, field: str, minimum: int) -> None:
    if not is_int(value) or not minimum <= value <= MAX_COUNT:  # the kernels take int64
        raise InvalidParameterError(
            f"{field}={shown(value)} must be an integer in {minimum}..{MAX_COUNT}",
            field=field, value=value,
        )  # fmt: skip


def _check_budget(value: object) -> float | None:
    """A time budget in seconds, None (or infinite) for none."""
    if value is None:
        return None
    if not is_number(value) or not value >= 0:  # NaN too
        raise InvalidParameterError(
            f"time_budget={shown(value)} must be a number of seconds >= 0",
            field="time_budget", value=value,
        )  # fmt: skip
    return float(value) if is_finite(value) else None  # more seconds than a float holds


# The arrays of a stored state, as to_bytes writes them (in either byte order).
_STATE_DTYPES: dict[str, np.dtype[Any]] = {
    "L": np.dtype("f8"),
    "visited": np.dtype("u1"),
    "blocked": np.dtype("u1"),
    "pending": np.dtype("i8"),
    "refine": np.dtype("i8"),
}


def _flag(value: object, field: str) -> bool:
    """A bool (numpy's too), else InvalidParameterError: a string such as "no" is true."""
    if not isinstance(value, bool | np.bool_):
        raise InvalidParameterError(
            f"{field} must be a bool, got {shown(value)}", field=field, value=value
        )
    return bool(value)


def _now(now: object) -> float:
    """A clock reading in seconds (``time.time()`` when None)."""
    if now is None:
        return time.time()
    try:
        t = float(now) if is_number(now) else math.nan
    except OverflowError:  # an int beyond 1.8e308
        t = math.nan
    if not math.isfinite(t):  # an infinite clock would expire even a TTL of inf
        raise InvalidParameterError(
            f"now={shown(now)} must be a time in seconds", field="now", value=now
        )
    return t
