"""Command line: ``python -m planner_core plan MAP ...``, ``figures`` and ``warmup``.

``plan`` loads a map (``.txt`` rows, ``.json``, or a ROS map_server ``.yaml``), converges
the activity landscape and rolls the path out from the start to the goal. It exits 0
whenever it ran (the status says whether the goal was reached) and 2, with one line on
stderr, for bad input: a missing or malformed map, a start or goal outside the map or on
an obstacle, bad ``X,Y`` syntax or a bad option.

Examples
--------
::

    python -m planner_core plan room.txt --start 2,3 --goal 37,37 --safety-margin 1
    python -m planner_core plan map.yaml --start 0,0 --goal 9,9 --model shunting --json
    python -m planner_core figures --out figures/
    python -m planner_core warmup   # compile the kernels into numba's cache (65-80 s, once)
"""

from __future__ import annotations

import argparse
import codecs
import io
import json
import os
import re
import sys
from collections.abc import Sequence
from typing import IO, Any, NoReturn

from .errors import PlannerError
from .grid import GridMap
from .navigation import PathResult
from .network import Network
from .params import Params

__all__ = ["main"]

Cell = tuple[int, int]

EXIT_OK = 0
EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {_one_line(message)}\n")


class _InputError(Exception):
    """Bad input found after parsing; its message is printed as the one error line."""


_INTEGER = re.compile(r"\s*[+-]?[0-9]+\s*", re.ASCII)


def _int(text: str) -> int:
    """An integer in ASCII digits: ``int()`` also takes other scripts' digits and ``_``."""
    if not _INTEGER.fullmatch(text):
        raise ValueError(text)
    return int(text)


def _cell(text: str) -> Cell:
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        return _int(parts[0]), _int(parts[1])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected X,Y (two integers separated by a comma), got {text!r}"
        ) from None


def _margin(text: str) -> int:
    try:
        value = _int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected an integer number of cells, got {text!r}"
        ) from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m planner_core``."""
    parser = _Parser(
        prog="python -m planner_core",
        description="Neural-dynamics trajectory planner (Luo et al.).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    plan = sub.add_parser(
        "plan",
        help="plan a path on a map file",
        description="Converge the activity landscape and roll the path out start..goal.",
    )
    plan.add_argument("map", metavar="MAP", help="map file: .txt rows, .json or ROS .yaml")
    plan.add_argument(
        "--start", type=_cell, required=True, metavar="X,Y",
        help="start cell: X the column, Y the row (row 0 first in a .txt map)",
    )  # fmt: skip
    plan.add_argument("--goal", type=_cell, required=True, metavar="X,Y", help="goal cell")
    plan.add_argument(
        "--model", choices=("discrete", "shunting"), default="discrete",
        help="eqs. (1)-(4) of the paper (default) or the shunting equation",
    )  # fmt: skip
    plan.add_argument(
        "--safety-margin", type=_margin, default=0, metavar="N",
        help="virtual-obstacle margin in cells (default 0)",
    )  # fmt: skip
    plan.add_argument(
        "--safety-mode", choices=("hard", "soft"), default="hard",
        help="hard: margin cells are blocked (default); soft: activity is attenuated there",
    )  # fmt: skip
    plan.add_argument(
        "--corner-cutting", action="store_true",
        help="allow diagonal steps between two blocked orthogonal cells",
    )  # fmt: skip
    plan.add_argument(
        "--move-rule", choices=("activity", "weighted"), default="activity",
        help="next cell: highest activity (eq. (5), default) or highest w_ij x_j",
    )  # fmt: skip
    plan.add_argument("--json", action="store_true", help="print the result as JSON")

    figures = sub.add_parser(
        "figures",
        help="reproduce Figs. 5-8 of the paper as PNGs",
        description="Write the PNGs of Figs. 5-8 and figures.md into DIR; print the table.",
    )
    figures.add_argument("--out", default="figures", metavar="DIR", help="output directory")

    sub.add_parser(
        "warmup",
        help="compile every kernel into numba's cache",
        description="Compile (or load from numba's cache) every kernel specialisation, so "
        "that the first plan in a new process does not wait for the compiler.",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    args = build_parser().parse_args(_glue_negative_cells(sys.argv[1:] if argv is None else argv))
    if isinstance(sys.stdout, io.TextIOWrapper) and sys.stdout.errors == "strict":
        # A map named "é.txt" on an ASCII terminal is escaped, not a UnicodeEncodeError; on
        # a UTF-8 one a name that is no UTF-8 is printed as its own bytes.
        utf8 = codecs.lookup(sys.stdout.encoding).name == "utf-8"
        sys.stdout.reconfigure(errors="surrogateescape" if utf8 else "backslashreplace")
    # Each command's output is written once it is done, so a failed write is told apart
    # from the command's own errors.
    out = io.StringIO()
    try:
        if args.command == "plan":
            status = _plan(args, out)
        elif args.command == "warmup":
            status = _warmup(out)
        else:
            status = _figures(args, out)
    except _InputError as exc:
        return _fail(str(exc))
    except PlannerError as exc:
        return _fail(exc.message)
    except MemoryError:
        return _fail("not enough memory for this map")
    try:
        _write_all(out.getvalue())
    except OSError as exc:
        # Nothing more can be said on stdout, and the flush at exit must not fail again
        # with a traceback. The reader went away (`| head`): quietly, as other tools.
        if sys.stdout is not None:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        if not isinstance(exc, BrokenPipeError):  # a full disk, /dev/full, no stdout
            sys.stderr.write(f"python -m planner_core: error: cannot write the output: {exc}\n")
        return 1
    return status


def _write_all(text: str) -> None:
    """``text`` on stdout, all of it or an OSError. Unbuffered (PYTHONUNBUFFERED, as in
    the Docker image), a text write goes to the file in one call that may take part of
    it and drop the rest without an error (a pipe whose reader left, ``ulimit -f``)."""
    stream = sys.stdout
    if stream is None:  # started with stdout closed (>&-)
        raise OSError("stdout is closed")
    raw = getattr(stream, "buffer", None)
    if raw is None:  # not a file (a test's capture)
        stream.write(text)
        stream.flush()
        return
    stream.flush()
    text = text.replace("\n", os.linesep)  # as the text layer would
    data = memoryview(text.encode(stream.encoding, stream.errors or "strict"))
    while data:
        written = raw.write(data)
        if not written:
            raise OSError("stdout took no more of the output")
        data = data[written:]
    raw.flush()


def _glue_negative_cells(argv: Sequence[str]) -> list[str]:
    """``--goal -1,2`` as ``--goal=-1,2``: argparse takes "-1,2" for an option otherwise and
    says only "expected one argument", where the cell check names the coordinate."""
    out: list[str] = []
    it = iter(argv)
    for arg in it:
        if arg in ("--start", "--goal"):
            value = next(it, None)
            if value is not None and value[:1] == "-" and value[1:2].isdigit():
                out.append(f"{arg}={value}")
                continue
            out.append(arg)
            if value is not None:
                out.append(value)
            continue
        out.append(arg)
    return out


def _fail(message: str) -> int:
    sys.stderr.write(f"python -m planner_core: error: {_one_line(message)}\n")
    return EXIT_USAGE


def _one_line(message: str) -> str:
    return " ".join(message.split())


def _load(path: str) -> GridMap:
    try:
        return GridMap.load(path)
    except FileNotFoundError:
        raise _InputError(f"map file {path!r} does not exist") from None
    except PlannerError:
        raise
    except (OSError, UnicodeDecodeError) as exc:
        raise _InputError(f"cannot read map file {path!r}: {exc}") from None
    except Exception as exc:  # a reader's own error (e.g. YAML syntax): still bad input
        raise _InputError(f"malformed map file {path!r}: {exc}") from None


def _plan(args: argparse.Namespace, out: IO[str]) -> int:
    grid = _load(args.map)
    params = Params(
        model=args.model,
        safety_margin=args.safety_margin,
        safety_mode=args.safety_mode,
        corner_cutting=args.corner_cutting,
        move_rule=args.move_rule,
    )
    net = Network(grid, args.goal, args.start, params)
    result = net.plan_path()
    if args.json:
        out.write(json.dumps(result_json(result)) + "\n")
    else:
        out.write(_summary(args, grid, result) + "\n")
        out.write("\n".join(render(grid, result.path, args.start, args.goal, net)) + "\n")
    return EXIT_OK


def result_json(result: PathResult) -> dict[str, Any]:
    """The ``--json`` document of a path result."""
    return {
        "status": str(result.status),
        "path": [[x, y] for x, y in result.path],
        "length": result.length,
        "turns": result.turns,
        "min_clearance": result.min_clearance,
        "iterations": result.iterations,
        "length_m": result.length_m,
        "mean_clearance": result.mean_clearance,
        "reason": result.reason,
    }


def _summary(args: argparse.Namespace, grid: GridMap, r: PathResult) -> str:
    def num(v: float | None) -> str:
        return "-" if v is None else f"{v:.2f}"

    lines = [
        f"map {args.map}: {grid.width}x{grid.height}, start {args.start}, goal {args.goal}, "
        f"{args.model} model, safety margin {args.safety_margin} ({args.safety_mode})",
        f"status: {r.status}" + (f" ({r.reason})" if r.reason else ""),
        f"path: {len(r.path)} cells, length {r.length:.2f} cells"
        + ("" if r.length_m is None else f" ({r.length_m:.2f} m)")
        + f", {r.turns} turns, clearance min {num(r.min_clearance)} "
        f"mean {num(r.mean_clearance)} cells, {r.iterations} iterations",
    ]
    return "\n".join(lines)


def render(
    grid: GridMap, path: Sequence[Cell], start: Cell, goal: Cell, net: Network | None = None
) -> list[str]:
    """The map as text, row y = 0 first (as in a ``.txt`` map).

    ``#`` obstacle, ``.`` free, ``+`` virtual obstacle, ``*`` path, ``S`` start, ``G`` goal.
    """
    rows = [list(r) for r in grid.to_rows()]
    if net is not None:
        virtual = net.virtual()
        for y, x in zip(*virtual.nonzero(), strict=True):
            rows[y][x] = "+"
    for x, y in path:
        rows[y][x] = "*"
    rows[start[1]][start[0]] = "S"
    rows[goal[1]][goal[0]] = "G"
    return ["".join(r) for r in rows]


def _figures(args: argparse.Namespace, out: IO[str]) -> int:
    try:
        from .figures import make_figures, table_markdown

        rows = make_figures(args.out)
    except ImportError as exc:
        raise _InputError(f"figures need matplotlib ({exc}); install the 'figures' extra") from None
    except OSError as exc:
        raise _InputError(f"cannot write figures to {args.out!r}: {exc}") from None
    out.write(table_markdown(rows) + "\n")
    for r in rows:
        out.write(f"wrote {r.png}\n")
    return EXIT_OK


def _warmup(out: IO[str]) -> int:
    from .warmup import VARIANTS, warm_up

    seconds = warm_up()
    print(f"{len(VARIANTS)} kernel variants ready in {seconds:.1f} s", file=out)
    return EXIT_OK
