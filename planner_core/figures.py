"""Figures 5-8 of Luo et al.: trajectories and activity landscapes, with and without margin.

Each case drives the vehicle with :meth:`Network.advance` (converged landscape before
every move) from the scenario's start until it arrives, then draws one PNG with two
panels: (A) the workspace -- obstacles black, virtual obstacles grey, the trajectory, S
and G -- and (B) the activity landscape as a 3-D surface.

The discrete model's activity falls by a factor ``beta * exp(-gamma) ~ 5e-4`` per cell,
so its linear activity is 1 at the goal and underflows to 0 a few cells away. Panel B
therefore shows the *normalised log-activity*: 1 at the goal, 0 at the least active
reached cell, and obstacles (real and virtual, whose activity is 0) drawn at -0.25 as the
paper's valleys. The shunting model keeps obstacles at a negative equilibrium, so its
extra figure shows the linear activity itself.

matplotlib is imported inside the functions: ``import planner_core`` never loads it.

Example
-------
>>> from planner_core.figures import make_figures
>>> rows = make_figures("out")          # doctest: +SKIP
>>> print(table_markdown(rows))         # doctest: +SKIP
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from .navigation import Status, path_metrics
from .network import Network
from .params import Params
from .scenarios import Scenario, double_u, four_doors_room

__all__ = ["FigureRow", "drive", "make_figures", "table_markdown"]

Cell = tuple[int, int]

# Height at which obstacle cells are drawn in the normalised log-activity surface.
_VALLEY = -0.25


@dataclass(frozen=True)
class FigureRow:
    """One case of the figures table. Lengths and clearances are in cells."""

    figure: str
    scenario: str
    model: str
    margin: int
    status: str
    path_length: float
    turns: int
    min_clearance: float | None
    mean_clearance: float | None
    moves: int
    png: str


def drive(net: Network, *, max_moves: int | None = None) -> tuple[list[Cell], Status]:
    """Drive the vehicle by :meth:`Network.advance` (converged mode) until it stops.

    Returns
    -------
    trajectory : list of (int, int)
        The cells visited, start first, without repeats of waiting or deadlocked steps.
    status : Status
        The last step's status: ``arrived``, ``unreachable``, or whatever held when
        ``max_moves`` (default: the number of cells) ran out.
    """
    start = net.position
    if start is None:
        raise ValueError("the network has no vehicle position")
    limit = net.grid.n_cells if max_moves is None else max_moves
    trajectory = [start]
    status = Status.ARRIVED if start == net.goal else Status.MOVING
    if status is not Status.ARRIVED:
        for step in net.advance(moves=limit):
            if step.position != trajectory[-1]:
                trajectory.append(step.position)
            status = step.status
    return trajectory, status


def make_figures(out_dir: str | os.PathLike[str]) -> list[FigureRow]:
    """Reproduce Figs. 5-8 (and the shunting landscape of Fig. 5) as PNGs in ``out_dir``.

    Cases: the double U (Figs. 5, 6) and the four-doors room (Figs. 7, 8), each with
    ``safety_margin`` 0 and 1 in hard mode, discrete model with the paper's parameters;
    plus the double U without margin in the shunting model. Also writes ``figures.md``,
    the table of :func:`table_markdown`.

    Parameters
    ----------
    out_dir : str or os.PathLike
        Directory for the PNGs and ``figures.md``; created if missing.

    Returns
    -------
    list of FigureRow
        One per PNG, in figure order.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cases: list[tuple[str, Scenario, Params]] = []
    du, room = double_u(), four_doors_room()
    cases.append(("fig5", du, Params()))
    cases.append(("fig6", du, Params(safety_margin=1)))
    cases.append(("fig7", room, Params()))
    cases.append(("fig8", room, Params(safety_margin=1)))
    cases.append(("fig5_shunting", du, Params(model="shunting")))
    rows = [_case(tag, sc, params, out) for tag, sc, params in cases]
    (out / "figures.md").write_text(table_markdown(rows) + "\n", encoding="utf-8")
    return rows


def table_markdown(rows: Sequence[FigureRow]) -> str:
    """The figures table in markdown (lengths and clearances in cells)."""

    def num(v: float | None) -> str:
        return "-" if v is None else f"{v:.2f}"

    lines = [
        "| figure | scenario | model | margin | status | path length | turns "
        "| min clearance | mean clearance |",
        "|---|---|---|---:|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r.figure} | {r.scenario} | {r.model} | {r.margin} | {r.status} "
            f"| {r.path_length:.2f} | {r.turns} | {num(r.min_clearance)} "
            f"| {num(r.mean_clearance)} |"
        )
    return "\n".join(lines)


# -- internals ----------------------------------------------------------------------------


def _case(tag: str, sc: Scenario, params: Params, out: Path) -> FigureRow:
    net = Network(sc.grid, sc.goal, sc.start, params)
    trajectory, status = drive(net)
    blocked = sc.grid.blocked
    clearance = None
    if blocked.any():
        edt = np.asarray(ndimage.distance_transform_edt(~blocked), dtype=np.float64)
        clearance = edt[[y for _, y in trajectory], [x for x, _ in trajectory]]
    length, turns, min_c, mean_c = path_metrics(trajectory, clearance)
    png = out / f"{tag}_{sc.name}_{params.model}_margin{params.safety_margin}.png"
    _draw(png, tag, sc, params, net, trajectory)
    return FigureRow(
        tag, sc.name, params.model, params.safety_margin, str(status), length, turns,
        min_c, mean_c, len(trajectory) - 1, str(png),
    )  # fmt: skip


def _surface(net: Network) -> tuple[NDArray[np.float64], str]:
    """Height of panel B and its axis label (module docstring)."""
    if net.params.model == "shunting":
        return net.values(), "activity"
    L = net.activity()
    finite = np.isfinite(L)
    low = float(L[finite].min()) if finite.any() else -1.0
    z = np.full(L.shape, _VALLEY)
    z[finite] = 1.0 - L[finite] / low if low < 0 else 1.0
    return z, "normalised log-activity"


def _draw(
    png: Path, tag: str, sc: Scenario, params: Params, net: Network, trajectory: list[Cell]
) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure

    h, w = sc.grid.shape
    fig = Figure(figsize=(11.0, 5.0), dpi=90)
    FigureCanvasAgg(fig)
    title = f"{sc.name}, {params.model} model, safety margin {params.safety_margin}"
    fig.suptitle(f"{tag}: {title}")

    # (A) workspace: 0 free (white), 1 virtual (grey), 2 obstacle (black).
    ax = fig.add_subplot(1, 2, 1)
    cells = np.zeros((h, w), dtype=np.int8)
    cells[net.virtual()] = 1
    cells[sc.grid.blocked] = 2
    cmap = ListedColormap(["white", "#b0b0b0", "black"])
    ax.imshow(cells, cmap=cmap, vmin=0, vmax=2, origin="lower", interpolation="nearest")
    xs = [c[0] for c in trajectory]
    ys = [c[1] for c in trajectory]
    ax.plot(xs, ys, color="tab:red", linewidth=2.0, marker=".", markersize=4)
    for (x, y), label, colour in ((sc.start, "S", "tab:blue"), (sc.goal, "G", "tab:green")):
        ax.plot([x], [y], marker="o", markersize=9, color=colour)
        ax.annotate(f"{label}({x},{y})", (x, y), textcoords="offset points", xytext=(6, 6),
                    color=colour, fontweight="bold")  # fmt: skip
    for name, door in sc.doors.items():
        # A dashed line across the gap, its name beside it on white: legible over a wall.
        dxs, dys = [c[0] for c in door], [c[1] for c in door]
        vertical = min(dxs) == max(dxs)  # a gap in a wall along y
        pad = (0.0, 0.5) if vertical else (0.5, 0.0)
        ax.plot([min(dxs) - pad[0], max(dxs) + pad[0]], [min(dys) - pad[1], max(dys) + pad[1]],
                color="purple", linewidth=1.5, linestyle="--")  # fmt: skip
        at = (max(dxs), float(np.mean(dys))) if vertical else (max(dxs), min(dys))
        ax.annotate(
            name, at, textcoords="offset points", xytext=(6, -4) if vertical else (4, -14),
            color="purple", bbox={"fc": "white", "ec": "none", "alpha": 0.8, "pad": 1},
        )  # fmt: skip
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(-0.5, h - 0.5)
    ax.set_xlabel("x (cells)")
    ax.set_ylabel("y (cells)")
    ax.set_title("A: workspace and trajectory")

    # (B) activity landscape.
    z, zlabel = _surface(net)
    ax3: Any = fig.add_subplot(1, 2, 2, projection="3d")
    gx, gy = np.meshgrid(np.arange(w), np.arange(h))
    ax3.plot_surface(gx, gy, z, cmap="viridis", linewidth=0, antialiased=False,
                     rstride=1, cstride=1)  # fmt: skip
    ax3.set_xlabel("x")
    ax3.set_ylabel("y")
    ax3.set_zlabel(zlabel)
    # The discrete model's obstacles have activity 0; their valleys are drawn, not computed.
    valleys = "" if params.model == "shunting" else f", obstacles drawn at {_VALLEY}"
    ax3.set_title(f"B: activity landscape at arrival{valleys}")
    ax3.view_init(elev=35, azim=-120)
    fig.savefig(png)
