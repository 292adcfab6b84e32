"""Model and planner parameters.

Defaults are the paper's (Luo et al., Section IV): the discrete model of eqs. (1)-(4) with
gamma = 3, E = 200, beta = 0.01 and eight lateral connections. The shunting model of Yang &
Meng uses its usual A = 10, B = D = 1, E = 100 and weights mu / d (mu = 1 over the 8
neighbours; over a wider field mu is scaled down so the total weight stays the same).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from ._values import is_finite, is_int, is_number
from .errors import InvalidParameterError, shown

__all__ = ["Params"]

Model = Literal["discrete", "shunting"]
SafetyMode = Literal["hard", "soft"]
MoveRule = Literal["activity", "weighted"]

# Largest count (iterations, moves, cells) we accept: the kernels take int64 arguments.
MAX_COUNT = 2**62

# Widest safety_margin in cells.
MAX_MARGIN = 64

# The values of the parameters that are names.
_NAMES = {
    "model": ("discrete", "shunting"),
    "safety_mode": ("hard", "soft"),
    "move_rule": ("activity", "weighted"),
}

# Largest A, B, D and E: the shunting terms multiply them (B = A/10 = E/100 = 1e155
# overflowed float64, and the landscape never converged).
MAX_MAGNITUDE = 1e100

# Largest receptive field we accept: beyond it a single connection spans several cells and
# the kernel's table of intermediate cells grows without helping the model.
MAX_RADIUS = 3.0
# Log units. Past it a deep band cell's activity is so far below 0 that float64 no longer
# tells its neighbours apart (at 1e30 the band was flat and the vehicle deadlocked), and
# its penalty (64² times this) overflows the kernels' float32.
MAX_ATTENUATION = 1e6


@dataclass(frozen=True)
class Params:
    """Parameters of one network.

    Parameters
    ----------
    model : {"discrete", "shunting"}
        ``"discrete"`` is eq. (1) of the paper; ``"shunting"`` the Yang & Meng membrane equation.
    gamma : float
        Weight decay of eq. (2), ``w = exp(-gamma * d**2)`` (discrete model).
    E : float
        External input magnitude: ``+E`` at the target, ``-E`` at obstacles. ``None`` picks the
        model's usual value (200 discrete, 100 shunting).
    beta : float
        Slope of the transfer function ``g`` of eq. (4), ``0 < beta``.
    radius : float
        Receptive field ``r`` in cells; the default sqrt(2) gives the paper's 8 neighbours.
    A, B, D, dt : float
        Shunting model: passive decay, upper and lower bounds, and the integration step in
        model time units.
    mu : float, optional
        Shunting model: weight scale, ``w = mu / d``. None (the default) picks 1 for the 8
        neighbours and, for a wider ``radius``, the value that keeps their total weight
        (0.55 at radius 2.3): with mu = 1 there the excitation would sustain itself.
    safety_margin : int
        Virtual-obstacle margin in cells, Chebyshev distance (the paper's Fig. 3 uses 1).
    safety_mode : {"hard", "soft"}
        ``"hard"`` blocks virtual cells (the paper); ``"soft"`` attenuates activity there.
    robot_radius, inflation_radius : float, optional
        Margin in metres (Nav2's names), Euclidean distance between cell centres; needs a map
        resolution. The margin band is the union of the cell and metre margins.
    corner_cutting : bool
        Allow a diagonal step or connection between two blocked orthogonal cells (the
        paper's literal weights). Off by default: a diagonal then needs one of its two
        orthogonal cells free.
    move_rule : {"activity", "weighted"}
        How the command location is picked among the better neighbours. ``"activity"`` is
        eq. (5): the neighbour with the highest activity ``x_j``. ``"weighted"`` picks the
        highest ``w_ij x_j`` instead: the neighbour that excites the vehicle's neuron most
        in eq. (1). It takes a diagonal step only when the diagonal neighbour is ahead by more
        than the weight it loses. That gives shorter paths, but it climbs a staircase
        across open areas unless ``turn_tolerance`` is raised (0.25-0.5); see the README.
    turn_tolerance : float
        Neighbours whose log-activity is within this of the best count as tied; among tied
        neighbours the one keeping the current heading wins (least turning).
    soft_attenuation : float
        Soft mode: log-attenuation of a cell on the band's outer edge. It grows with the
        square of the depth into the band, to margin² times this next to an obstacle.
        ``None`` means one straight step's cost, ``ln(1/beta) + gamma``.
    tolerance : float
        Convergence tolerance on the log-activity (a relative tolerance on the activity).
    max_iterations : int
        Iteration cap of :meth:`Network.converge`.
    """

    model: Model = "discrete"
    gamma: float = 3.0
    E: float | None = None
    beta: float = 0.01
    radius: float = math.sqrt(2.0)
    A: float = 10.0
    B: float = 1.0
    D: float = 1.0
    mu: float | None = None
    dt: float = 0.1
    safety_margin: int = 0
    safety_mode: SafetyMode = "hard"
    robot_radius: float | None = None
    inflation_radius: float | None = None
    corner_cutting: bool = False
    move_rule: MoveRule = "activity"
    turn_tolerance: float = 1e-6
    soft_attenuation: float | None = None
    tolerance: float = 1e-12
    max_iterations: int = 1_000_000

    def __post_init__(self) -> None:
        # A str first (numpy's and enums' too, held as plain str): `in` on a numpy array
        # compares it item by item, then fails.
        for name, allowed in _NAMES.items():
            value = getattr(self, name)
            if not isinstance(value, str) or value not in allowed:
                _bad(name, value, f"must be {' or '.join(repr(a) for a in allowed)}")
            self._hold(name, str(value))
        # Numbers are held as Python floats and ints whatever the caller passed (numpy
        # scalars, ints too large for a float): the compiled kernels take only those.
        for name in ("gamma", "beta", "A", "B", "D", "mu", "dt", "radius", "tolerance", "E"):
            value = getattr(self, name)
            if value is None and name in ("mu", "E"):
                continue
            if not is_number(value):
                _bad(name, value, "must be a number")
            if not is_finite(value) or value <= 0:
                _bad(name, value, "must be a finite number > 0")
            if name in ("A", "B", "D", "E") and float(value) > MAX_MAGNITUDE:
                _bad(name, value, f"must be at most {MAX_MAGNITUDE:g}")
            self._hold(name, float(value))
        if not 1.0 <= self.radius <= MAX_RADIUS:
            _bad("radius", self.radius, f"must be between 1 and {MAX_RADIUS} cells")
        if min(self.weight(d) for d in self._distances()) < sys.float_info.min:
            # A zero weight would cut the connection and its log would be -inf.
            if self.model == "discrete":
                _bad("gamma", self.gamma, "makes a lateral weight underflow to 0")
            _bad("mu", self.weight_scale, "makes a lateral weight underflow to 0")
        wsum = self._weight_sum()
        if self.model == "discrete" and self.beta * wsum >= 1.0:
            # Then the activity could grow without bound through eq. (1).
            _bad("beta", self.beta, "beta times the sum of the weights must be < 1")
        if self.model == "shunting" and self.B * wsum >= self.A:
            # The same bound: the shunting equation's gain at low activity is B sum(w) / A.
            # At 1 or more the excitation sustains itself, the activity no longer falls
            # away from the goal, and converging crawls over a plateau that deadlocks.
            # Named after a parameter the caller set, not mu's default.
            name = self._set_first("mu", "A", "B")
            _bad(
                name, self.weight_scale if name == "mu" else getattr(self, name),
                f"gives B * sum of the weights = {self.B * wsum:.4g} >= "
                f"A = {self.A:g}: the lateral excitation would sustain itself; use a "
                f"larger A, or a smaller B or mu",
            )  # fmt: skip
        if self.model == "discrete" and _peak_input(self.gamma, self.beta, self.radius) >= 1.0:
            # Then g of eq. (4) caps the target's neighbours at 1, the target's own value:
            # the landscape is flat around the goal and eq. (5) finds no better neighbour.
            _bad(
                "gamma", self.gamma,
                f"with beta={self.beta:g} and radius={self.radius:g} makes the activity "
                "next to the target saturate at 1 (eq. (4)), so no move leads to the goal; "
                "use a larger gamma or a smaller beta",
            )  # fmt: skip
        if self.e_input <= wsum * self.upper_bound:
            _bad("E", self.E, "must exceed the summed lateral input so obstacles stay inhibited")
        if self.model == "discrete" and self.e_input < 1.0:
            _bad("E", self.E, "must be >= 1 so the target saturates at activity 1")
        if not is_int(self.safety_margin):
            _bad("safety_margin", self.safety_margin, "must be an integer number of cells")
        if not 0 <= self.safety_margin <= MAX_MARGIN:
            _bad("safety_margin", self.safety_margin, f"must be between 0 and {MAX_MARGIN} cells")
        self._hold("safety_margin", int(self.safety_margin))
        for name in ("robot_radius", "inflation_radius"):
            value = getattr(self, name)
            if value is None:
                continue
            if not is_finite(value) or value < 0:
                _bad(name, value, "must be a finite number of metres >= 0")
            self._hold(name, float(value))
        if not isinstance(self.corner_cutting, bool | np.bool_):
            _bad("corner_cutting", self.corner_cutting, "must be a boolean")
        self._hold("corner_cutting", bool(self.corner_cutting))
        for name in ("turn_tolerance", "soft_attenuation"):
            value = getattr(self, name)
            if name == "soft_attenuation" and value is None:
                continue
            if not is_finite(value) or value < 0:
                _bad(name, value, "must be a finite number >= 0")
            self._hold(name, float(value))
        if self.soft_attenuation is not None and self.soft_attenuation > MAX_ATTENUATION:
            why = f"must be at most {MAX_ATTENUATION:g} (for a wall, use safety_mode='hard')"
            _bad("soft_attenuation", self.soft_attenuation, why)
        if not (is_int(self.max_iterations) and 1 <= self.max_iterations <= MAX_COUNT):
            _bad("max_iterations", self.max_iterations, f"must be an integer in 1..{MAX_COUNT}")
        self._hold("max_iterations", int(self.max_iterations))

    def _hold(self, name: str, value: object) -> None:
        object.__setattr__(self, name, value)  # frozen: only __post_init__ sets fields

    # -- derived values -------------------------------------------------------------------

    @property
    def e_input(self) -> float:
        """The input magnitude ``E`` with the model's default filled in."""
        if self.E is not None:
            return float(self.E)
        return 200.0 if self.model == "discrete" else 100.0

    def _set_first(self, *names: str) -> str:
        """The first of ``names`` the caller gave a value other than its default, else the
        first: the field an error about several of them is reported at."""
        for name in names:
            if getattr(self, name) != type(self).__dataclass_fields__[name].default:
                return name
        return names[0]

    @property
    def weight_scale(self) -> float:
        """The shunting model's ``mu`` with its default filled in (see the class doc)."""
        if self.mu is not None:
            return float(self.mu)
        eight = 4.0 + 4.0 / math.sqrt(2.0)
        return min(1.0, eight / sum(1.0 / d for d in self._distances()))

    @property
    def upper_bound(self) -> float:
        """Largest activity a cell can hold: 1 (discrete, ``g <= 1``) or ``B`` (shunting)."""
        return 1.0 if self.model == "discrete" else self.B

    @property
    def straight_cost(self) -> float:
        """Log-activity lost per straight step far from the goal (discrete model)."""
        return math.log(1.0 / self.beta) + self.gamma

    @property
    def diagonal_penalty(self) -> float:
        """Log-units a diagonal neighbour gives up against a straight one when the command
        location is chosen: ``ln w(1) - ln w(sqrt 2)`` for ``"weighted"``, 0 for eq. (5)."""
        if self.move_rule == "activity":
            return 0.0
        # In logs: the weights themselves can underflow when radius 1 leaves out diagonals.
        if self.model == "discrete":
            return self.gamma  # -gamma * 1 against -gamma * 2
        return 0.5 * math.log(2.0)  # mu / 1 against mu / sqrt(2)

    @property
    def attenuation(self) -> float:
        """Soft-mode log-attenuation next to an obstacle."""
        if self.soft_attenuation is not None:
            return self.soft_attenuation
        return self.straight_cost

    def weight(self, d: float) -> float:
        """Lateral connection weight at Euclidean distance ``d`` cells (eq. (2) or mu / d)."""
        if self.model == "discrete":
            return math.exp(-self.gamma * d * d)
        return self.weight_scale / d

    def _distances(self) -> list[float]:
        """Lengths of the lateral connections within the radius, in cells."""
        return [math.hypot(dx, dy) for dx, dy in _offsets(self.radius)]

    def _weight_sum(self) -> float:
        return sum(self.weight(d) for d in self._distances())

    # -- conversion -----------------------------------------------------------------------

    def to_dict(self, *, resolve: bool = True) -> dict[str, Any]:
        """All parameters as a JSON-compatible dict (``E`` and ``mu`` resolved unless
        ``resolve=False``)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        if resolve:
            out["E"] = self.e_input
            out["mu"] = self.weight_scale
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Params:
        """Build from a mapping, rejecting unknown keys by name."""
        if not isinstance(data, Mapping):
            _bad("params", data, "must be a mapping of parameter names to values")
        known = {f.name for f in dataclasses.fields(cls)}
        for key in data:
            if key not in known:
                _bad(str(key), data[key], f"is not a parameter (known: {', '.join(sorted(known))})")
        return cls(**dict(data))

    def replace(self, **changes: Any) -> Params:
        """A copy with some parameters changed (validated again, unknown names refused as
        :meth:`from_dict` refuses them)."""
        return type(self).from_dict({**self.to_dict(resolve=False), **changes})


def _offsets(radius: float) -> list[tuple[int, int]]:
    """The (dx, dy) of the lateral connections within ``radius`` cells."""
    r = int(math.floor(radius))
    return [
        (dx, dy)
        for dx in range(-r, r + 1)
        for dy in range(-r, r + 1)
        if (dx or dy) and math.hypot(dx, dy) <= radius + 1e-9
    ]


@functools.lru_cache(maxsize=64)
def _peak_input(gamma: float, beta: float, radius: float) -> float:
    """The largest input ``sum_j w_ij x_j`` of a cell other than the target, on an open
    field, of the discrete model's fixed point while no such cell saturates.

    Below ``g``'s knee every free cell holds ``beta`` times its input, so the inputs solve
    a linear system; iterated from the target's own contribution they converge (ratio
    ``beta * sum(w) < 1``, checked before). An open field is the worst case: an obstacle
    or the map's edge only removes inputs. Activity falls ~``beta * w`` a cell, so a
    patch of 8 connection radii holds everything that matters.
    """
    r = int(math.floor(radius))
    links = [(dx, dy, math.exp(-gamma * (dx * dx + dy * dy))) for dx, dy in _offsets(radius)]
    half = 8 * r
    n = 2 * half + 1
    target = np.zeros((n + 2 * r, n + 2 * r))
    target[half + r, half + r] = 1.0
    x = target.copy()  # activity, padded by r so every shift stays in the array
    for _ in range(1000):
        s = np.zeros((n, n))
        for dx, dy, w in links:
            s += w * x[r + dy : r + dy + n, r + dx : r + dx + n]
        s[half, half] = 0.0  # the target: its own activity is 1, not a sum
        new = target.copy()
        new[r : r + n, r : r + n] += beta * s
        done = np.max(np.abs(new - x)) <= 1e-15 * np.max(new)
        x = new
        if done:
            break
    return float(s.max())


def _bad(name: str, value: object, why: str) -> None:
    raise InvalidParameterError(f"parameter {name}={shown(value)} {why}", field=name, value=value)
