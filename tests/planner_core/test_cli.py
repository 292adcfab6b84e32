"""The command line, run as a real process: ``python -m planner_core ...``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

ROWS = [
    "..........",
    "..........",
    "..#####...",
    "......#...",
    "......#...",
    "..........",
]
JSON_KEYS = {"status", "path", "length", "turns", "min_clearance", "iterations"}


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return subprocess.run(
        [sys.executable, "-m", "planner_core", *args],
        cwd=cwd, env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip


def write_txt(tmp_path: Path) -> Path:
    path = tmp_path / "map.txt"
    path.write_text("\n".join(ROWS) + "\n", encoding="utf-8")
    return path


def write_json_rows(tmp_path: Path) -> Path:
    path = tmp_path / "rows.json"
    path.write_text(json.dumps({"rows": ROWS}), encoding="utf-8")
    return path


def write_json_cells(tmp_path: Path) -> Path:
    obstacles = [[x, y] for y, row in enumerate(ROWS) for x, ch in enumerate(row) if ch == "#"]
    path = tmp_path / "cells.json"
    path.write_text(
        json.dumps({"width": len(ROWS[0]), "height": len(ROWS), "obstacles": obstacles}),
        encoding="utf-8",
    )
    return path


def write_yaml(tmp_path: Path) -> Path:
    # map_server: black (0) occupied, white (254) free; the top image row is y = height-1.
    h, w = len(ROWS), len(ROWS[0])
    pixels = [" ".join("0" if ch == "#" else "254" for ch in ROWS[h - 1 - r]) for r in range(h)]
    (tmp_path / "map.pgm").write_text(f"P2\n{w} {h}\n255\n" + "\n".join(pixels) + "\n")
    path = tmp_path / "map.yaml"
    path.write_text(
        "image: map.pgm\nresolution: 0.5\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n",
        encoding="utf-8",
    )
    return path


WRITERS = [write_txt, write_json_rows, write_json_cells, write_yaml]


@pytest.mark.parametrize("writer", WRITERS, ids=lambda f: f.__name__)
def test_plan_json_for_every_map_format(tmp_path: Path, writer) -> None:  # type: ignore[no-untyped-def]
    path = writer(tmp_path)
    proc = run("plan", str(path), "--start", "3,0", "--goal", "3,4", "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    doc = json.loads(proc.stdout)
    assert JSON_KEYS <= set(doc)
    assert doc["status"] == "arrived"
    assert doc["path"][0] == [3, 0] and doc["path"][-1] == [3, 4]
    assert all(isinstance(c, list) and len(c) == 2 for c in doc["path"])
    assert all(ROWS[y][x] == "." for x, y in doc["path"])
    # Consecutive cells are 8-neighbours.
    for (ax, ay), (bx, by) in zip(doc["path"], doc["path"][1:], strict=False):
        assert max(abs(ax - bx), abs(ay - by)) == 1
    assert isinstance(doc["length"], float) and doc["length"] > 4
    assert isinstance(doc["turns"], int)
    assert isinstance(doc["min_clearance"], float) and doc["min_clearance"] >= 1.0
    assert isinstance(doc["iterations"], int) and doc["iterations"] >= 1
    if writer is write_yaml:
        assert doc["length_m"] == pytest.approx(doc["length"] * 0.5)
    else:
        assert doc["length_m"] is None


OPTIONS = [
    [],
    ["--model", "shunting"],
    ["--safety-margin", "1"],
    ["--safety-margin", "1", "--safety-mode", "soft"],
    ["--corner-cutting"],
    ["--move-rule", "weighted"],
]


def test_plan_options(tmp_path: Path) -> None:
    path = write_txt(tmp_path)
    base = ("plan", str(path), "--start", "3,0", "--goal", "3,4", "--json")
    with ThreadPoolExecutor(max_workers=4) as pool:
        procs = list(pool.map(lambda extra: run(*base, *extra, cwd=tmp_path), OPTIONS))
    results = {}
    for extra, proc in zip(OPTIONS, procs, strict=True):
        assert proc.returncode == 0, (extra, proc.stderr)
        doc = json.loads(proc.stdout)
        assert doc["status"] == "arrived", extra
        results[" ".join(extra)] = doc
    assert results["--safety-margin 1"]["min_clearance"] > results[""]["min_clearance"]
    assert results["--model shunting"]["path"][-1] == [3, 4]


def test_move_rule_weighted_takes_the_shorter_route(tmp_path: Path) -> None:
    # The map of test_the_weighted_rule_takes_the_straight_route_where_eq5_steps_aside.
    path = tmp_path / "aside.txt"
    rows = ["............#.#..", "..#..#....##..#.#", "..#..#.....##....", "..............##."]
    path.write_text("\n".join(rows) + "\n", "utf-8")
    base = ("plan", str(path), "--start", "16,0", "--goal", "0,1", "--json")
    with ThreadPoolExecutor(max_workers=2) as pool:
        eq5, weighted = pool.map(
            lambda extra: run(*base, *extra, cwd=tmp_path), ([], ["--move-rule", "weighted"])
        )
    assert eq5.returncode == weighted.returncode == 0, (eq5.stderr, weighted.stderr)
    assert json.loads(eq5.stdout)["length"] == pytest.approx(9 + 7 * 2**0.5)
    doc = json.loads(weighted.stdout)
    assert doc["length"] == pytest.approx(11 + 5 * 2**0.5) and [10, 3] in doc["path"]


def test_plan_unreachable_is_not_an_error(tmp_path: Path) -> None:
    path = tmp_path / "walled.txt"
    path.write_text("..#..\n..#..\n..#..\n", encoding="utf-8")
    proc = run("plan", str(path), "--start", "0,0", "--goal", "4,2", "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["status"] == "unreachable"
    assert doc["path"] == [[0, 0]]
    assert doc["reason"]


def test_plan_human_output_draws_the_path(tmp_path: Path) -> None:
    path = write_txt(tmp_path)
    proc = run("plan", str(path), "--start", "3,0", "--goal", "3,4", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert "status: arrived" in proc.stdout
    drawing = lines[-len(ROWS) :]
    assert drawing[0][3] == "S" and drawing[4][3] == "G"
    assert sum(row.count("*") for row in drawing) >= 3  # round the wall's end
    for row, original in zip(drawing, ROWS, strict=True):
        for ch, orig in zip(row, original, strict=True):
            assert (ch == "#") == (orig == "#")


BAD_CASES = [
    ("missing-file", ["plan", "nope.txt", "--start", "0,0", "--goal", "1,1"], "nope.txt"),
    ("ragged-rows", ["plan", "ragged.txt", "--start", "0,0", "--goal", "1,0"], "rows[1]"),
    ("bad-char", ["plan", "char.txt", "--start", "0,0", "--goal", "1,0"], "character"),
    ("bad-json", ["plan", "broken.json", "--start", "0,0", "--goal", "1,0"], "JSON"),
    ("json-keys", ["plan", "keys.json", "--start", "0,0", "--goal", "1,0"], "rows"),
    ("bad-yaml", ["plan", "broken.yaml", "--start", "0,0", "--goal", "1,0"], "YAML"),
    ("yaml-no-image", ["plan", "noimage.yaml", "--start", "0,0", "--goal", "1,0"], "image"),
    ("suffix", ["plan", "map.bmp", "--start", "0,0", "--goal", "1,0"], ".bmp"),
    # Regressions (an audit): a directory was "an unknown map file type ''", and a JSON map
    # with the keys of two kinds was read as one of them.
    ("directory", ["plan", "adir", "--start", "0,0", "--goal", "1,0"], "Is a directory"),
    ("json-two-kinds", ["plan", "two.json", "--start", "0,0", "--goal", "1,0"], "mixes"),
    ("start-outside", ["plan", "map.txt", "--start", "10,0", "--goal", "1,0"], "start"),
    ("goal-outside", ["plan", "map.txt", "--start", "0,0", "--goal", "0,6"], "goal"),
    ("start-blocked", ["plan", "map.txt", "--start", "2,2", "--goal", "1,0"], "start"),
    ("goal-blocked", ["plan", "map.txt", "--start", "0,0", "--goal", "6,3"], "goal"),
    ("start-syntax", ["plan", "map.txt", "--start", "1;2", "--goal", "1,0"], "--start"),
    ("goal-syntax", ["plan", "map.txt", "--start", "0,0", "--goal", "1,2,3"], "--goal"),
    ("goal-float", ["plan", "map.txt", "--start", "0,0", "--goal", "1.5,2"], "--goal"),
    # Regression: int() read other scripts' digits ("\u0661" is Arabic-Indic 1) and "1_0".
    ("start-digits", ["plan", "map.txt", "--start", "\u0661,0", "--goal", "1,0"], "--start"),
    ("goal-underscore", ["plan", "map.txt", "--start", "0,0", "--goal", "1_0,0"], "--goal"),
    ("margin-digits", ["plan", "map.txt", "--start", "0,0", "--goal", "1,0",
                       "--safety-margin", "\u0661"], "--safety-margin"),
    # Regression: argparse took "-1,2" for an option ("expected one argument").
    ("goal-negative", ["plan", "map.txt", "--start", "0,0", "--goal", "-1,2"], "goal"),
    ("no-goal", ["plan", "map.txt", "--start", "0,0"], "--goal"),
    ("model", ["plan", "map.txt", "--start", "0,0", "--goal", "1,0", "--model", "x"], "--model"),
    ("margin", ["plan", "map.txt", "--start", "0,0", "--goal", "1,0", "--safety-margin", "-1"],
     "--safety-margin"),
    ("margin-big", ["plan", "map.txt", "--start", "0,0", "--goal", "1,0", "--safety-margin",
                    "100"], "safety_margin"),
    ("mode", ["plan", "map.txt", "--start", "0,0", "--goal", "1,0", "--safety-mode", "x"],
     "--safety-mode"),
    ("move-rule", ["plan", "map.txt", "--start", "0,0", "--goal", "1,0", "--move-rule", "x"],
     "--move-rule"),
    ("unknown-option", ["plan", "map.txt", "--start", "0,0", "--goal", "1,0", "--fast"], "--fast"),
    ("no-command", [], "COMMAND"),
    ("bad-command", ["fly"], "fly"),
]  # fmt: skip


@pytest.fixture(scope="module")
def bad_runs(
    tmp_path_factory: pytest.TempPathFactory,
) -> dict[str, subprocess.CompletedProcess[str]]:
    """Every bad-input case, run concurrently once (each process pays numba's import)."""
    tmp_path = tmp_path_factory.mktemp("bad")
    write_txt(tmp_path)
    (tmp_path / "ragged.txt").write_text("...\n..\n", encoding="utf-8")
    (tmp_path / "char.txt").write_text("..x\n...\n", encoding="utf-8")
    (tmp_path / "broken.json").write_text('{"rows": [', encoding="utf-8")
    (tmp_path / "keys.json").write_text('{"cells": []}', encoding="utf-8")
    (tmp_path / "broken.yaml").write_text("image: [\n", encoding="utf-8")
    (tmp_path / "noimage.yaml").write_text(
        "image: missing.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n",
        encoding="utf-8",
    )
    (tmp_path / "map.bmp").write_bytes(b"BM")
    (tmp_path / "adir").mkdir()
    (tmp_path / "two.json").write_text(
        '{"width": 3, "height": 1, "obstacles": [], "rows": ["#.."]}', encoding="utf-8"
    )
    with ThreadPoolExecutor(max_workers=4) as pool:
        futures = {name: pool.submit(run, *args, cwd=tmp_path) for name, args, _ in BAD_CASES}
        return {name: f.result() for name, f in futures.items()}


@pytest.mark.parametrize(
    ("name", "needle"), [(c[0], c[2]) for c in BAD_CASES], ids=[c[0] for c in BAD_CASES]
)
def test_bad_input_exits_2_with_one_line(
    bad_runs: dict[str, subprocess.CompletedProcess[str]], name: str, needle: str
) -> None:
    proc = bad_runs[name]
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert "error" in lines[0] and needle in lines[0], lines[0]
    assert "Traceback" not in proc.stderr


def test_help(tmp_path: Path) -> None:
    proc = run("--help", cwd=tmp_path)
    assert proc.returncode == 0
    assert "plan" in proc.stdout and "figures" in proc.stdout
    proc = run("plan", "--help", cwd=tmp_path)
    assert proc.returncode == 0
    for option in ("--start", "--goal", "--model", "--safety-margin", "--safety-mode",
                   "--corner-cutting", "--move-rule", "--json"):  # fmt: skip
        assert option in proc.stdout


def test_a_map_name_the_terminal_cannot_print_gets_no_traceback(tmp_path: Path) -> None:
    # Regression (an audit): "é.txt" on an ASCII stdout was a UnicodeEncodeError, exit 1.
    (tmp_path / "\u00e9.txt").write_text("\n".join(ROWS) + "\n", encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONIOENCODING": "ascii"}
    proc = subprocess.run(
        [sys.executable, "-m", "planner_core", "plan", "\u00e9.txt", "--start", "3,0",
         "--goal", "3,4"],
        cwd=tmp_path, env=env, capture_output=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr.decode()
    assert b"\\xe9.txt" in proc.stdout and b"status: arrived" in proc.stdout
    # A name that is no UTF-8 (the byte 0xE9) under UTF-8 mode is printed as its own bytes,
    # as before (a verification: overriding surrogateescape printed "\udce9").
    name = b"\xe9b.txt"
    with open(os.path.join(os.fsencode(tmp_path), name), "wb") as f:
        f.write(("\n".join(ROWS) + "\n").encode())
    # And on a strict UTF-8 stdout (PYTHONIOENCODING=utf-8, or an en_US.UTF-8 locale).
    for utf8 in ({"PYTHONUTF8": "1"}, {"PYTHONIOENCODING": "utf-8"}):
        env = {**os.environ, "PYTHONPATH": str(ROOT), **utf8}
        if "PYTHONIOENCODING" not in utf8:
            env.pop("PYTHONIOENCODING", None)
        proc = subprocess.run(
            [sys.executable.encode(), b"-m", b"planner_core", b"plan", name, b"--start",
             b"3,0", b"--goal", b"3,4"],
            cwd=tmp_path, env=env, capture_output=True, timeout=120,
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr.decode()
        assert name in proc.stdout and b"status: arrived" in proc.stdout, utf8


@pytest.mark.parametrize("unbuffered", ["", "1"])
def test_a_reader_that_goes_away_gets_no_traceback(tmp_path: Path, unbuffered: str) -> None:
    # Regression (an audit): `plan ... | head -1` ended in a BrokenPipeError traceback.
    # Unbuffered (the Docker image's PYTHONUNBUFFERED), one write took part of the output
    # and dropped the rest without an error, and the exit status was 0 (a verification).
    (tmp_path / "open.txt").write_text(("." * 400 + "\n") * 400, encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": unbuffered}
    proc = subprocess.Popen(
        [sys.executable, "-m", "planner_core", "plan", "open.txt", "--start", "0,0",
         "--goal", "399,399"],
        cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    assert proc.stdout is not None and proc.stderr is not None
    # Gone before the plan is done (it takes a second to import and converge): the whole
    # output is written at the end, in one write, which then fails.
    proc.stdout.close()
    with proc.stderr:
        err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 1
    assert "Traceback" not in err, err


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
@pytest.mark.parametrize("unbuffered", ["", "1"])
@pytest.mark.parametrize(
    ("where", "reason"),
    [
        ("full", "[Errno 28] No space left on device"),
        ("closed", "stdout is closed"),
        ("limited", "[Errno 27] File too large"),
    ],
)
def test_output_that_cannot_be_written_is_one_line(
    tmp_path: Path, unbuffered: str, where: str, reason: str
) -> None:
    # Regression (an audit): `plan ... > /dev/full` ended in an OSError traceback; with
    # stdout closed (>&-) in an AttributeError one; and unbuffered (the Docker image's
    # PYTHONUNBUFFERED) under `ulimit -f` the one write was cut short and the status was
    # 0 with no message (a verification). The 400x400 drawing is 160 kB.
    (tmp_path / "open.txt").write_text(("." * 400 + "\n") * 400, encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": unbuffered}
    argv = [sys.executable, "-m", "planner_core", "plan", "open.txt", "--start", "0,0",
            "--goal", "399,399"]  # fmt: skip
    shell = {"full": "", "closed": "exec >&-; ", "limited": "ulimit -f 20; "}[where]
    argv = ["sh", "-c", shell + 'exec "$@"', "sh", *argv]
    target = "/dev/full" if where == "full" else tmp_path / "out.txt"
    with open(target, "w") as out:
        proc = subprocess.run(
            argv, cwd=tmp_path, env=env, stdout=out, stderr=subprocess.PIPE, text=True,
            timeout=120,
        )  # fmt: skip
    assert proc.returncode == 1
    assert proc.stderr.splitlines() == [
        f"python -m planner_core: error: cannot write the output: {reason}"
    ]


def test_running_out_of_memory_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    from planner_core import cli
    from planner_core.network import Network

    def exhausted(self: Network) -> None:
        raise MemoryError

    monkeypatch.setattr(Network, "plan_path", exhausted)
    assert cli.main(["plan", str(write_txt(tmp_path)), "--start", "0,0", "--goal", "1,0"]) == 2
    err = capsys.readouterr().err
    assert err == "python -m planner_core: error: not enough memory for this map\n"


def test_importing_the_cli_does_not_import_matplotlib(tmp_path: Path) -> None:
    code = (
        "import sys, planner_core, planner_core.cli, planner_core.figures, "
        "planner_core.scenarios; assert 'matplotlib' not in sys.modules, 'matplotlib'"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr


def test_figures_command(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    out = tmp_path / "figs"
    proc = run("figures", "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "| figure | scenario |" in proc.stdout
    assert (out / "figures.md").is_file()
    assert len(list(out.glob("*.png"))) == 5
