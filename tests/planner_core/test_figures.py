"""Figures 5-8: PNGs are written and the virtual obstacles buy clearance."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

pytest.importorskip("matplotlib")

from planner_core import Network, Params, Status  # noqa: E402
from planner_core.figures import FigureRow, drive, make_figures, table_markdown  # noqa: E402
from planner_core.scenarios import double_u  # noqa: E402

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def rows(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[FigureRow]]:
    out = tmp_path_factory.mktemp("figures")
    return out, make_figures(out)


def test_every_case_is_drawn(rows: tuple[Path, list[FigureRow]]) -> None:
    out, result = rows
    cases = {(r.scenario, r.model, r.margin) for r in result}
    assert cases == {
        ("double_u", "discrete", 0),
        ("double_u", "discrete", 1),
        ("four_doors_room", "discrete", 0),
        ("four_doors_room", "discrete", 1),
        ("double_u", "shunting", 0),
    }
    for r in result:
        png = Path(r.png)
        assert png.parent == out
        data = png.read_bytes()
        assert len(data) > 1000
        assert data[:8] == PNG_SIGNATURE
        # IHDR: a real image, wider than tall (two panels side by side).
        assert data[12:16] == b"IHDR"
        width, height = struct.unpack(">II", data[16:24])
        assert width > height > 100


def test_every_vehicle_arrives(rows: tuple[Path, list[FigureRow]]) -> None:
    for r in rows[1]:
        assert r.status == "arrived", r
        assert r.moves >= 21  # G is 21 rows from S in the double U; further in the room
        assert r.path_length >= r.moves


@pytest.mark.parametrize("scenario", ["double_u", "four_doors_room"])
def test_virtual_obstacles_increase_clearance(
    rows: tuple[Path, list[FigureRow]], scenario: str
) -> None:
    by_margin = {r.margin: r for r in rows[1] if r.scenario == scenario and r.model == "discrete"}
    plain, safe = by_margin[0], by_margin[1]
    assert plain.min_clearance is not None and safe.min_clearance is not None
    assert safe.min_clearance > plain.min_clearance
    assert safe.min_clearance >= 2.0  # Chebyshev margin 1: never next to an obstacle
    assert safe.mean_clearance is not None and plain.mean_clearance is not None
    assert safe.mean_clearance > plain.mean_clearance
    assert safe.path_length >= plain.path_length  # safety costs some length


def test_table_is_written(rows: tuple[Path, list[FigureRow]]) -> None:
    out, result = rows
    text = (out / "figures.md").read_text(encoding="utf-8")
    assert text.strip() == table_markdown(result)
    lines = text.strip().splitlines()
    assert len(lines) == 2 + len(result)
    assert "min clearance" in lines[0] and "mean clearance" in lines[0]


def test_drive_matches_the_planned_path() -> None:
    sc = double_u()
    for margin in (0, 1):
        params = Params(safety_margin=margin)
        driven, status = drive(Network(sc.grid, sc.goal, sc.start, params))
        planned = Network(sc.grid, sc.goal, sc.start, params).plan_path()
        assert status == Status.ARRIVED
        assert driven == planned.path
