"""planner_core.grid.GridMap: constructors, conventions, errors and round trips."""

from __future__ import annotations

import copy
import io
import json
import math
import pickle
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from PIL import Image

from planner_core.errors import (
    InvalidMapError,
    InvalidParameterError,
    MapTooLargeError,
    OutOfBoundsError,
)
from planner_core.grid import DEFAULT_MAX_CELLS, GridMap

ROOT = Path(__file__).resolve().parents[2]


def pgm_p5(pixels: np.ndarray, maxval: int = 255) -> bytes:
    """A P5 file from (h, w) samples, top image row first."""
    h, w = pixels.shape
    dtype = ">u1" if maxval < 256 else ">u2"
    return f"P5\n{w} {h}\n{maxval}\n".encode() + pixels.astype(dtype).tobytes()


def png(pixels: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, "PNG")
    return buf.getvalue()


# ---------------------------------------------------------------- constructors


def test_from_rows_row_zero_is_y_zero() -> None:
    g = GridMap.from_rows(["#..", "..#"])
    assert (g.width, g.height, g.shape, g.n_cells, g.n_blocked) == (3, 2, (2, 3), 6, 2)
    assert g.is_blocked((0, 0)) and g.is_blocked((2, 1))
    assert not g.is_blocked((2, 0))
    assert g.blocked[0, 0] and g.blocked[1, 2]
    assert g.to_rows() == ["#..", "..#"]
    assert g.resolution is None and g.origin == (0.0, 0.0, 0.0)


def test_from_cells_and_to_dict() -> None:
    g = GridMap.from_cells(4, 3, [(3, 0), (1, 2), (1, 2)], resolution=0.25, origin=(1, -2, 0.5))
    assert g.to_rows() == ["...#", "....", ".#.."]
    assert g.to_dict() == {
        "width": 4,
        "height": 3,
        "obstacles": [[3, 0], [1, 2]],
        "resolution": 0.25,
        "origin": [1.0, -2.0, 0.5],
    }
    assert GridMap.from_cells(2, 2, []).n_blocked == 0
    assert GridMap.from_cells(2, 2, iter([[np.int64(1), np.int32(1)]])).is_blocked((1, 1))
    assert GridMap.from_cells(2, 2, np.array([[0, 1]])).is_blocked((0, 1))
    # Regression: a cell list that is not a list raised a bare TypeError.
    for bad in (None, 5, "01", {"x": 1}):
        with pytest.raises(InvalidMapError, match="obstacles must be a list") as exc:
            GridMap.from_cells(2, 2, bad)  # type: ignore[arg-type]
        assert exc.value.field == "obstacles"


@pytest.mark.parametrize(
    "blocked",
    [
        [[True, False], [False, False]],
        np.array([[1, 0], [0, 0]], dtype=np.uint8),
        np.array([[1.0, 0.0], [0.0, 0.0]]),
        np.asfortranarray(np.array([[True, False], [False, False]])),
        np.array([[True, True, False], [False, False, False]])[:, ::2],
    ],
)
def test_from_array_accepts_bool_like(blocked: Any) -> None:
    g = GridMap.from_array(blocked)
    assert g.to_rows() == ["#.", ".."]
    assert g.blocked.dtype == np.bool_
    assert g.blocked.flags.c_contiguous
    assert not g.blocked.flags.writeable
    assert GridMap(blocked) == g


def test_from_array_copies_and_never_mutates() -> None:
    src = np.zeros((3, 4), dtype=bool)
    src[1, 2] = True
    g = GridMap.from_array(src)
    assert not np.shares_memory(g.blocked, src)
    assert src.flags.writeable
    src[0, 0] = True
    assert not g.is_blocked((0, 0))
    with pytest.raises(ValueError):
        g.blocked[0, 0] = True
    # A read-only input is copied too (so nobody else can change the map).
    ro = np.ones((2, 2), dtype=bool)
    ro.setflags(write=False)
    assert not np.shares_memory(GridMap.from_array(ro).blocked, ro)


def test_from_occupancy_grid_row_zero_is_y_zero() -> None:
    msg = {
        "info": {"width": 3, "height": 2, "resolution": 0.1, "origin": [1.0, 2.0, 0.0]},
        "data": [100, 0, -1, 64, 65, 0],
    }
    before = json.dumps(msg)
    g = GridMap.from_occupancy_grid(msg)
    assert json.dumps(msg) == before
    # data[0..2] is y = 0 (bottom of the world).
    assert g.to_rows() == ["#.#", ".#."]
    assert g.resolution == 0.1 and g.origin == (1.0, 2.0, 0.0)
    assert GridMap.from_occupancy_grid(msg, unknown_blocked=False).to_rows() == ["#..", ".#."]
    assert GridMap.from_occupancy_grid(msg, occupied_threshold=100).to_rows() == ["#.#", "..."]
    assert GridMap.from_occupancy_grid(msg, occupied_threshold=64).to_rows() == ["#.#", "##."]


def test_from_occupancy_grid_ros_pose_origin_and_overrides() -> None:
    yaw = 0.7
    msg = {
        "info": {
            "width": 2,
            "height": 1,
            "resolution": 0.05,
            "origin": {
                "position": {"x": -3.5, "y": 4.0, "z": 0.0},
                "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)},
            },
        },
        "data": np.array([0, 100], dtype=np.int8),
    }
    g = GridMap.from_occupancy_grid(msg)
    assert g.origin[:2] == (-3.5, 4.0)
    assert g.origin[2] == pytest.approx(yaw)
    assert g.to_rows() == [".#"]
    g2 = GridMap.from_occupancy_grid(msg, resolution=1.0, origin=(0, 0, 0))
    assert (g2.resolution, g2.origin) == (1.0, (0.0, 0.0, 0.0))
    no_meta = GridMap.from_occupancy_grid({"info": {"width": 1, "height": 1}, "data": [0]})
    assert (no_meta.resolution, no_meta.origin) == (None, (0.0, 0.0, 0.0))


@pytest.mark.parametrize(
    ("q", "yaw"),
    [
        # An audit: huge finite components overflowed to a NaN yaw, which the map kept
        # (and a Redis-stored map then failed to load: a 500 on every call).
        ({"x": 1e200, "y": 1e200, "z": -1e200, "w": 1e200}, 0.0),
        ({"z": 1e-310, "w": 1e-310}, math.pi / 2),
        # Not a unit quaternion: the yaw of its direction, 2 atan2(z, w).
        ({"z": 2.0, "w": 1.0}, 2 * math.atan2(2.0, 1.0)),
        ({"z": -3.0, "w": 0.0}, math.pi),
    ],
)
def test_an_occupancy_grid_quaternion_of_any_scale_gives_its_yaw(q, yaw) -> None:
    pose = {"position": {"x": 0, "y": 0}, "orientation": q}
    msg = {"info": {"width": 1, "height": 1, "origin": pose}, "data": [0]}
    assert GridMap.from_occupancy_grid(msg).origin[2] == pytest.approx(yaw)


def test_the_zero_quaternion_is_refused() -> None:
    zero = {"x": 0, "y": 0, "z": 0, "w": 0}
    msg = {
        "info": {
            "width": 1,
            "height": 1,
            "origin": {"position": {"x": 0, "y": 0}, "orientation": zero},
        },
        "data": [0],
    }
    with pytest.raises(InvalidMapError) as exc:
        GridMap.from_occupancy_grid(msg)
    assert exc.value.field == "info.origin.orientation"


@pytest.mark.parametrize(
    "obj",
    [
        {"rows": ["#.", ".."], "resolution": 0.5, "origin": [1, 2, 0]},
        {"width": 2, "height": 2, "obstacles": [[0, 0]], "resolution": 0.5, "origin": [1, 2, 0]},
        {
            "info": {"width": 2, "height": 2, "resolution": 0.5, "origin": [1, 2, 0]},
            "data": [100, 0, 0, 0],
        },
    ],
    ids=["rows", "cells", "occupancy"],
)
def test_from_json_dispatch(obj: dict[str, Any]) -> None:
    expected = GridMap.from_rows(["#.", ".."], resolution=0.5, origin=(1, 2, 0))
    assert GridMap.from_json(obj) == expected
    assert GridMap.from_json(obj, resolution=2.0).resolution == 2.0


def test_from_json_defaults() -> None:
    g = GridMap.from_json({"width": 3, "height": 1})
    assert (g.n_blocked, g.resolution, g.origin) == (0, None, (0.0, 0.0, 0.0))
    assert GridMap.from_json({"rows": ["."], "origin": None}).origin == (0.0, 0.0, 0.0)


def test_load_by_suffix(tmp_path: Path) -> None:
    expected = GridMap.from_rows(["#..", ".#."], resolution=0.5, origin=(1, 1, 0))
    (tmp_path / "m.txt").write_text("#..\r\n.#.\n\n\n")
    (tmp_path / "m.json").write_text(json.dumps(expected.to_dict()))
    (tmp_path / "img.pgm").write_bytes(pgm_p5(np.array([[255, 0, 255], [0, 255, 255]])))
    (tmp_path / "m.yml").write_text("image: img.pgm\nresolution: 0.5\norigin: [1, 1, 0]\n")
    assert GridMap.load(tmp_path / "m.txt", resolution=0.5, origin=(1, 1, 0)) == expected
    assert GridMap.load(str(tmp_path / "m.json")) == expected
    assert GridMap.load(tmp_path / "m.yml") == expected
    assert GridMap.load(tmp_path / "m.txt").resolution is None
    with pytest.raises(FileNotFoundError):
        GridMap.load(tmp_path / "missing.txt")


@pytest.mark.parametrize("sep", ["\u2028", "\u2029", "\x85", "\x1c", "\x0b", "\x0c"])
def test_a_row_file_breaks_rows_at_newlines_only(tmp_path: Path, sep: str) -> None:
    # Regression (an audit): str.splitlines() made "..<U+2028>.." two rows of a 2-wide
    # map, silently; the character is named as from_rows names it.
    # The rows around it as long as the row without it (a verification: the long row
    # then blamed the next one for its length).
    for second in (".....", "...."):
        (tmp_path / "m.txt").write_text(f"..{sep}..\n{second}\n", encoding="utf-8")
        with pytest.raises(InvalidMapError, match="unknown character") as err:
            GridMap.load(tmp_path / "m.txt")
        assert err.value.field == "rows[0]" and err.value.value == sep
        with pytest.raises(InvalidMapError) as direct:
            GridMap.from_rows([f"..{sep}..", second])
        assert str(err.value) == str(direct.value)


def test_a_row_file_with_old_mac_line_ends_loads(tmp_path: Path) -> None:
    (tmp_path / "m.txt").write_bytes(b"....\r.##.\r....\r")
    assert GridMap.load(tmp_path / "m.txt") == GridMap.from_rows(["....", ".##.", "...."])


def test_a_ros_yaml_number_without_a_dot_is_a_number(tmp_path: Path) -> None:
    # Regression (an audit): YAML 1.1 reads 5e-2 as a string; map_server's yaml-cpp, and
    # now load(), read the number.
    (tmp_path / "img.pgm").write_bytes(pgm_p5(np.array([[255, 0, 255]])))
    meta = "image: img.pgm\nresolution: 5e-2\norigin: [-1e1, 2E+0, 0]\nfree_thresh: 1e-1\n"
    (tmp_path / "m.yaml").write_text(meta)
    g = GridMap.load(tmp_path / "m.yaml")
    assert (g.resolution, g.origin, g.n_blocked) == (0.05, (-10.0, 2.0, 0.0), 1)
    (tmp_path / "m.yaml").write_text("image: img.pgm\nresolution: 5e\n")
    with pytest.raises(InvalidMapError, match="resolution"):
        GridMap.load(tmp_path / "m.yaml")
    # An origin given as a pose too (a review).
    pose = "origin: {position: {x: 1e-3, y: -2e1}, orientation: {z: 0, w: 1e0}}\n"
    (tmp_path / "m.yaml").write_text("image: img.pgm\nresolution: 5e-2\n" + pose)
    assert GridMap.load(tmp_path / "m.yaml").origin == (0.001, -20.0, 0.0)
    # Only the numeric fields: an image file named 1e5 is still a name (a verification).
    (tmp_path / "1e5").write_bytes(pgm_p5(np.array([[255, 0, 255]])))
    (tmp_path / "m.yaml").write_text("image: 1e5\nresolution: 5e-2\n")
    assert GridMap.load(tmp_path / "m.yaml").n_blocked == 1


@pytest.mark.parametrize(
    ("meta", "match"),
    [
        ("image: a.pgm\nimage: b.pgm\nresolution: 0.05\n", "duplicate key 'image'"),
        ("image: a.pgm\nresolution: 0.05\nresolution: 0.1\n", "duplicate key 'resolution'"),
        (
            "a: &a {image: a.pgm}\nb: &b {image: b.pgm, resolution: 0.1}\n<<: *a\n<<: *b\n",
            "duplicate key '<<'",
        ),
        (
            "image: a.pgm\nresolution: 0.05\norigin: {position: {x: 1, x: 2}}\n",
            "duplicate key 'x'",
        ),
    ],
)
def test_a_ros_yaml_that_map_server_would_not_read_is_refused(
    tmp_path: Path, meta: str, match: str
) -> None:
    # Regression (an audit): a second image: line silently won (which of two maps?).
    (tmp_path / "a.pgm").write_bytes(pgm_p5(np.array([[255, 0]])))
    (tmp_path / "b.pgm").write_bytes(pgm_p5(np.array([[0, 0]])))
    (tmp_path / "m.yaml").write_text(meta)
    with pytest.raises(InvalidMapError, match=re.escape(match)):
        GridMap.load(tmp_path / "m.yaml")
    for negate, blocked in (("1", 1), ("true", 1), ("false", 1), ("0", 1)):
        (tmp_path / "m.yaml").write_text(f"image: a.pgm\nresolution: 0.05\nnegate: {negate}\n")
        assert GridMap.load(tmp_path / "m.yaml").n_blocked == blocked


def test_a_ros_yaml_may_merge_keys_and_mix_1_with_1_0(tmp_path: Path) -> None:
    # A verification: the duplicate-key check refused YAML merge keys ("<<: *base").
    (tmp_path / "a.pgm").write_bytes(pgm_p5(np.array([[255, 0]])))
    meta = (
        "base: &base {image: a.pgm, resolution: 0.1}\n"
        "<<: *base\nresolution: 0.05\nextra: {1: x, 1.0: y}\n"
    )
    (tmp_path / "m.yaml").write_text(meta)
    g = GridMap.load(tmp_path / "m.yaml")
    assert (g.resolution, g.n_blocked) == (0.05, 1)
    merged = "a: &a {image: a.pgm}\nb: &b {resolution: 0.1}\n<<: [*a, *b]\n"
    (tmp_path / "m.yaml").write_text(merged)
    assert GridMap.load(tmp_path / "m.yaml").resolution == 0.1


@pytest.mark.parametrize(
    ("name", "content", "match"),
    [
        ("m.txt", b"..\x80.\n....\n", "is not UTF-8 text"),
        ("m.json", b"\xff\xfe{}", "is not UTF-8 text"),
        ("m.yaml", b"image: \xff.pgm\n", "is not UTF-8 text"),
        ("m.json", b"[" * 100_000 + b"]" * 100_000, "is not valid JSON"),
        ("m.yaml", b"[" * 100_000 + b"]" * 100_000, "is not valid YAML"),
        ("m.json", b'{"width": ' + b"1" * 5000 + b', "height": 1}', "is not valid JSON"),
        ("m.yaml", b"image: m.pgm\nnegate: " + b"1" * 5000 + b"\n", "is not valid YAML"),
    ],
    ids=["txt-bytes", "json-bytes", "yaml-bytes", "json-deep", "yaml-deep", "json-int", "yaml-int"],
)
def test_load_names_a_file_it_cannot_parse(
    tmp_path: Path, name: str, content: bytes, match: str
) -> None:
    # Regression: these raised a bare UnicodeDecodeError, RecursionError or ValueError.
    (tmp_path / name).write_bytes(content)
    with pytest.raises(InvalidMapError, match=match) as err:
        GridMap.load(tmp_path / name)
    assert err.value.field == "path"


@pytest.mark.parametrize("name", ["zero.txt", "zero.json", "map.yaml"])
def test_load_stops_reading_a_file_too_big_for_any_map(tmp_path: Path, name: str) -> None:
    # Regression: a symlink to /dev/zero was read until memory ran out.
    (tmp_path / name).symlink_to("/dev/zero")
    if name == "map.yaml":
        (tmp_path / name).unlink()
        (tmp_path / name).write_text("image: zero.pgm\nresolution: 0.05\n")
        (tmp_path / "zero.pgm").symlink_to("/dev/zero")
    with pytest.raises(InvalidMapError, match="is larger than") as err:
        GridMap.load(tmp_path / name, max_cells=100)
    assert err.value.field == ("image" if name == "map.yaml" else "path")


def test_load_refuses_a_regular_file_too_big_without_reading_it(tmp_path: Path) -> None:
    path = tmp_path / "m.txt"
    with path.open("wb") as f:  # sparse: 4 GB long, nothing written
        f.truncate(4 << 30)
    with pytest.raises(InvalidMapError, match="is larger than") as err:
        GridMap.load(path, max_cells=100)
    assert err.value.value == str(path)
    # The same limit leaves room for a map of max_cells cells, as a .txt and as JSON.
    rows = ["." * 10] * 10
    path.write_text("\r\n".join(rows) + "\r\n")
    assert GridMap.load(path, max_cells=100).shape == (10, 10)
    obstacles = [[x, y] for x in range(10) for y in range(10) if (x, y) != (0, 0)]
    (tmp_path / "m.json").write_text(
        json.dumps({"width": 10, "height": 10, "obstacles": obstacles}, indent=4)
    )
    assert GridMap.load(tmp_path / "m.json", max_cells=100).shape == (10, 10)


# ---------------------------------------------------------------- ROS map_server


def write_ros_map(tmp_path: Path, image: bytes, name: str, **meta: Any) -> Path:
    (tmp_path / "maps").mkdir(exist_ok=True)
    (tmp_path / "maps" / name).write_bytes(image)
    fields = {"image": name, "resolution": 0.05, "origin": [0.0, 0.0, 0.0], **meta}
    path = tmp_path / "maps" / "map.yaml"
    path.write_text(yaml.safe_dump(fields))
    return path


def test_ros_yaml_pgm_round_trip_flip_and_world_conventions(tmp_path: Path) -> None:
    h, w = 6, 8
    pixels = np.full((h, w), 254, dtype=np.uint8)  # free
    pixels[0, 3] = 0  # black pixel in the TOP image row
    pixels[h - 1, 0] = 0  # bottom-left pixel
    pixels[2, 5] = 205  # map_saver's "unknown" grey
    origin = [-1.5, 2.25, 0.4]
    path = write_ros_map(
        tmp_path, pgm_p5(pixels), "room.pgm", origin=origin, occupied_thresh=0.65, free_thresh=0.196
    )
    # Run from another directory: the image path is relative to the YAML, not the cwd.
    g = GridMap.from_ros_yaml(path)
    assert (g.width, g.height, g.resolution, g.origin) == (w, h, 0.05, tuple(origin))
    assert g.is_blocked((3, h - 1))  # top image row lands at y = height - 1
    assert g.is_blocked((0, 0))  # bottom-left pixel is cell (0, 0)
    assert g.is_blocked((5, h - 1 - 2))  # unknown is blocked by default ...
    assert g.n_blocked == 3
    free_unknown = GridMap.from_ros_yaml(path, unknown_blocked=False)
    assert not free_unknown.is_blocked((5, h - 1 - 2))  # ... unless told otherwise
    # World <-> cell as Nav2: floor((w - origin) / resolution); centre at +0.5 cell.
    cx, cy = g.cell_to_world((3, h - 1))
    assert cx == pytest.approx(-1.5 + 3.5 * 0.05)
    assert cy == pytest.approx(2.25 + (h - 0.5) * 0.05)
    assert g.world_to_cell((cx, cy)) == (3, h - 1)
    assert g.world_to_cell((-1.5, 2.25)) == (0, 0)
    assert g.world_to_cell((-1.5 + 0.0499, 2.25 + 0.0501)) == (0, 1)
    assert g.world_to_cell((-1.5 + w * 0.05 - 1e-9, 2.25)) == (w - 1, 0)
    for outside in [
        (-1.5 - 1e-9, 2.25),
        (-1.5 + w * 0.05 + 1e-9, 2.3),
        (0.0, 2.25 + h * 0.05 + 1e-6),
    ]:
        with pytest.raises(OutOfBoundsError) as info:
            g.world_to_cell(outside)
        assert info.value.field == "point"
        assert str(outside[0]) in info.value.message
    # Same map again through GridMap.load and from_ros directly.
    assert GridMap.load(path) == g
    meta = yaml.safe_load(path.read_text())
    assert GridMap.from_ros(meta, (path.parent / "room.pgm").read_bytes()) == g


def test_ros_yaml_absolute_image_path(tmp_path: Path) -> None:
    img = tmp_path / "abs.pgm"
    img.write_bytes(pgm_p5(np.array([[0, 255]])))
    (tmp_path / "sub").mkdir()
    y = tmp_path / "sub" / "m.yaml"
    y.write_text(yaml.safe_dump({"image": str(img), "resolution": 1.0, "origin": [0, 0, 0]}))
    assert GridMap.from_ros_yaml(y).to_rows() == ["#."]


# Occupancy p = 1 - v/255 (negate 0). Defaults: occupied p > 0.65, free p < 0.196.
# v:   0 -> p 1.0 occupied; 89 -> p 0.651 occupied; 90 -> p 0.647 unknown;
#    205 -> p 0.196 unknown (not < 0.196); 206 -> p 0.192 free; 255 -> free.
ROS_VALUES = np.array([[0, 89, 90, 205, 206, 255]], dtype=np.uint8)


@pytest.mark.parametrize(
    ("meta", "unknown_blocked", "expected"),
    [
        ({}, True, "####.."),
        ({}, False, "##...."),
        ({"mode": "trinary"}, True, "####.."),
        ({"negate": 1}, True, ".#####"),  # p = v/255: 206, 255 occupied; 0 free
        ({"negate": 1}, False, "...###"),
        ({"mode": "scale"}, True, "##...."),  # in between is a cost, hence free
        ({"occupied_thresh": 0.9, "free_thresh": 0.5}, False, "#....."),
        # raw: v is the occupancy percent: 0 free, 89 and 90 > 65 occupied, > 100 unknown
        ({"mode": "raw"}, True, ".#####"),
        ({"mode": "raw"}, False, ".##..."),
    ],
)
def test_ros_modes(meta: dict[str, Any], unknown_blocked: bool, expected: str) -> None:
    full = {"resolution": 0.1, "origin": [0, 0, 0], **meta}
    g = GridMap.from_ros(full, pgm_p5(ROS_VALUES), unknown_blocked=unknown_blocked)
    assert g.to_rows() == [expected]


def test_ros_raw_mode_values() -> None:
    v = np.array([[0, 65, 66, 100, 101, 255]], dtype=np.uint8)
    meta = {"resolution": 1.0, "origin": [0, 0, 0], "mode": "raw", "negate": 1}
    assert GridMap.from_ros(meta, pgm_p5(v)).to_rows() == ["..####"]
    assert GridMap.from_ros(meta, pgm_p5(v), unknown_blocked=False).to_rows() == ["..##.."]


def test_ros_16bit_and_pgm_maxval_use_the_image_max() -> None:
    meta = {"resolution": 1.0, "origin": [0, 0, 0]}
    v16 = np.array([[0, 65535, 40000, 60000]], dtype=np.uint16)
    # p = 1 - v/65535: 1.0 occ, 0 free, 0.39 unknown, 0.084 free
    assert GridMap.from_ros(meta, pgm_p5(v16, 65535)).to_rows() == ["#.#."]
    assert GridMap.from_ros(meta, png(v16)).to_rows() == ["#.#."]
    v10 = np.array([[0, 10, 5]])
    assert GridMap.from_ros(meta, pgm_p5(v10, 10), unknown_blocked=False).to_rows() == ["#.."]


def test_ros_rgb_is_averaged_and_alpha_follows_map_server() -> None:
    meta = {"resolution": 1.0, "origin": [0, 0, 0]}
    rgb = np.array([[[255, 255, 255], [0, 0, 0], [255, 0, 0], [255, 255, 0]]], dtype=np.uint8)
    # means 255, 0, 85 (p 0.67 occupied), 170 (p 0.33 unknown)
    assert GridMap.from_ros(meta, png(rgb), unknown_blocked=False).to_rows() == [".##."]
    assert GridMap.from_ros(meta, png(rgb)).to_rows() == [".###"]
    # Alpha, trinary: averaged in as a fourth channel (Nav2 map_io), so a transparent
    # white pixel is (255*3 + 0)/4 -> p 0.25: unknown; an opaque white one is free.
    rgba = np.array(
        [[[255, 255, 255, 255], [255, 255, 255, 0], [0, 0, 0, 0], [0, 0, 0, 255]]], dtype=np.uint8
    )
    assert GridMap.from_ros(meta, png(rgba)).to_rows() == [".###"]
    assert GridMap.from_ros(meta, png(rgba), unknown_blocked=False).to_rows() == ["..##"]
    # Scale: any pixel that is not fully opaque is unknown.
    scale = {**meta, "mode": "scale"}
    assert GridMap.from_ros(scale, png(rgba), unknown_blocked=False).to_rows() == ["...#"]
    assert GridMap.from_ros(scale, png(rgba)).to_rows() == [".###"]
    # Grey + alpha behaves like RGBA with R = G = B.
    la = np.array([[[255, 255], [255, 0]]], dtype=np.uint8)
    assert GridMap.from_ros(meta, png(la)).to_rows() == [".#"]


def test_ros_palette_png() -> None:
    idx = np.array([[0, 1, 1, 0]], dtype=np.uint8)
    im = Image.fromarray(idx, "P")
    im.putpalette([255, 255, 255, 0, 0, 0])
    buf = io.BytesIO()
    im.save(buf, "PNG")
    g = GridMap.from_ros({"resolution": 1.0, "origin": [0, 0, 0]}, buf.getvalue())
    assert g.to_rows() == [".##."]


# ---------------------------------------------------------------- errors


ERROR_CASES: list[Any] = [
    # (callable, exception class, field, text that must appear in the message)
    pytest.param(
        lambda: GridMap.from_rows(["...", ".."]),
        InvalidMapError,
        "rows[1]",
        "expected 3",
        id="ragged",
    ),
    pytest.param(
        lambda: GridMap.from_rows(["...", ".x."]),
        InvalidMapError,
        "rows[1]",
        "'x' at column 1",
        id="bad-char",
    ),
    pytest.param(
        lambda: GridMap.from_rows(["..", ".\u00e9"]),
        InvalidMapError,
        "rows[1]",
        "'\u00e9'",
        id="bad-unicode-char",
    ),
    pytest.param(lambda: GridMap.from_rows([]), InvalidMapError, "rows", "[]", id="no-rows"),
    pytest.param(
        lambda: GridMap.from_rows(["", ""]), InvalidMapError, "rows[0]", "empty", id="empty-rows"
    ),
    pytest.param(lambda: GridMap.from_rows("#.."), InvalidMapError, "rows", "str", id="rows-str"),
    pytest.param(
        lambda: GridMap.from_rows(["..", 7]), InvalidMapError, "rows[1]", "7", id="row-not-str"
    ),
    pytest.param(
        lambda: GridMap.from_cells(3, 3, [(0, 0), (3, 1)]),
        InvalidMapError,
        "obstacles[1]",
        "[3, 1]",
        id="cell-outside",
    ),
    pytest.param(
        lambda: GridMap.from_cells(3, 3, [(0, -1)]),
        InvalidMapError,
        "obstacles[0]",
        "[0, -1]",
        id="cell-negative",
    ),
    pytest.param(
        lambda: GridMap.from_cells(3, 3, [(0, 0), (1.5, 1)]),
        InvalidMapError,
        "obstacles[1]",
        "1.5",
        id="cell-float",
    ),
    pytest.param(
        lambda: GridMap.from_cells(3, 3, [(0, 0, 0)]),
        InvalidMapError,
        "obstacles[0]",
        "(0, 0, 0)",
        id="cell-triple",
    ),
    pytest.param(
        lambda: GridMap.from_cells(0, 3, []), InvalidMapError, "width", "0", id="width-zero"
    ),
    pytest.param(
        lambda: GridMap.from_cells(3, -2, []), InvalidMapError, "height", "-2", id="height-negative"
    ),
    pytest.param(
        lambda: GridMap.from_cells(3, 2.0, []), InvalidMapError, "height", "2.0", id="height-float"
    ),
    pytest.param(
        lambda: GridMap.from_array(np.zeros((0, 4))),
        InvalidMapError,
        "height",
        "0",
        id="array-no-rows",
    ),
    pytest.param(
        lambda: GridMap.from_array(np.zeros((4, 0))),
        InvalidMapError,
        "width",
        "0",
        id="array-no-cols",
    ),
    pytest.param(
        lambda: GridMap.from_array(np.zeros(4)), InvalidMapError, "blocked", "(4,)", id="array-1d"
    ),
    pytest.param(
        lambda: GridMap.from_array([[0, 2]]), InvalidMapError, "blocked", "2", id="array-value"
    ),
    pytest.param(
        lambda: GridMap.from_array([["a"]]), InvalidMapError, "blocked", "<U1", id="array-dtype"
    ),
    pytest.param(
        lambda: GridMap.from_array([[1, 0], [1]]),
        InvalidMapError,
        "blocked",
        "rectangular",
        id="array-ragged",
    ),
    pytest.param(
        lambda: GridMap.from_rows(["." * 5] * 4, max_cells=19),
        MapTooLargeError,
        "cells",
        "20",
        id="too-large-rows",
    ),
    pytest.param(
        lambda: GridMap.from_cells(100, 100, [], max_cells=9999),
        MapTooLargeError,
        "cells",
        "10000",
        id="too-large-cells",
    ),
    pytest.param(
        lambda: GridMap.from_array(np.zeros((3, 3)), max_cells=8),
        MapTooLargeError,
        "cells",
        "9",
        id="too-large-array",
    ),
    pytest.param(
        lambda: GridMap.from_rows(["."], resolution=0.0),
        InvalidMapError,
        "resolution",
        "0.0",
        id="resolution-zero",
    ),
    pytest.param(
        lambda: GridMap.from_rows(["."], resolution=-1),
        InvalidMapError,
        "resolution",
        "-1",
        id="resolution-negative",
    ),
    pytest.param(
        lambda: GridMap.from_rows(["."], resolution=float("nan")),
        InvalidMapError,
        "resolution",
        "nan",
        id="resolution-nan",
    ),
    pytest.param(
        lambda: GridMap.from_rows(["."], resolution=float("inf")),
        InvalidMapError,
        "resolution",
        "inf",
        id="resolution-inf",
    ),
    pytest.param(
        lambda: GridMap.from_rows(["."], resolution="0.05"),
        InvalidMapError,
        "resolution",
        "'0.05'",
        id="resolution-str",
    ),
    pytest.param(
        lambda: GridMap.from_rows(["."], resolution=True),
        InvalidMapError,
        "resolution",
        "True",
        id="resolution-bool",
    ),
    pytest.param(
        lambda: GridMap.from_rows(["."], origin=(1.0,)),
        InvalidMapError,
        "origin",
        "(1.0,)",
        id="origin-short",
    ),
    # Regressions: a 0-d array passed as a sequence, and list() or len() raised a bare
    # TypeError (here and in the cell and point checks below).
    pytest.param(
        lambda: GridMap.from_rows(["."], origin=np.array(1.0)),
        InvalidMapError,
        "origin",
        "array(1.)",
        id="origin-0d-array",
    ),
    pytest.param(
        lambda: GridMap.from_rows(["."], origin=(0, float("nan"), 0)),
        InvalidMapError,
        "origin",
        "nan",
        id="origin-nan",
    ),
    pytest.param(
        lambda: GridMap.from_rows(["."], max_cells=0),
        InvalidParameterError,
        "max_cells",
        "0",
        id="max-cells",
    ),
    pytest.param(
        lambda: GridMap.from_occupancy_grid({"info": {"width": 2, "height": 2}, "data": [0] * 3}),
        InvalidMapError,
        "data",
        "3",
        id="data-length",
    ),
    pytest.param(
        # Regression: bytes became a 0-d array ("got shape ()").
        lambda: GridMap.from_occupancy_grid({"info": {"width": 2, "height": 1}, "data": b"\0\0"}),
        InvalidMapError,
        "data",
        "bytes",
        id="data-bytes",
    ),
    pytest.param(
        lambda: GridMap.from_occupancy_grid({"info": {"width": 2, "height": 1}, "data": [0, 101]}),
        InvalidMapError,
        "data[1]",
        "101",
        id="data-high",
    ),
    pytest.param(
        # Regression: an integer beyond int64 raised numpy's bare OverflowError.
        lambda: GridMap.from_occupancy_grid(
            {"info": {"width": 2, "height": 1}, "data": [0, 10**20]}
        ),
        InvalidMapError,
        "data[1]",
        str(10**20),
        id="data-beyond-int64",
    ),
    pytest.param(
        # 2**63 fits uint64 only: the int64 cast wrapped it round and the error named
        # -9223372036854775808.
        lambda: GridMap.from_occupancy_grid(
            {"info": {"width": 1, "height": 1}, "data": np.array([2**63], dtype=np.uint64)}
        ),
        InvalidMapError,
        "data[0]",
        f"= {2**63} is",
        id="data-uint64",
    ),
    pytest.param(
        lambda: GridMap.from_occupancy_grid({"info": {"width": 2, "height": 1}, "data": [-2, 0]}),
        InvalidMapError,
        "data[0]",
        "-2",
        id="data-low",
    ),
    pytest.param(
        lambda: GridMap.from_occupancy_grid({"info": {"width": 2, "height": 1}, "data": [0, 0.5]}),
        InvalidMapError,
        "data[1]",
        "0.5",
        id="data-float",
    ),
    pytest.param(
        lambda: GridMap.from_occupancy_grid({"info": {"width": 2, "height": 1}, "data": [0, "x"]}),
        InvalidMapError,
        "data[1]",
        "'x'",
        id="data-str",
    ),
    pytest.param(
        lambda: GridMap.from_occupancy_grid({"info": {"width": 2, "height": 1}, "data": "ab"}),
        InvalidMapError,
        "data",
        "str",
        id="data-not-list",
    ),
    pytest.param(
        lambda: GridMap.from_occupancy_grid({"data": []}),
        InvalidMapError,
        "info",
        "None",
        id="no-info",
    ),
    pytest.param(
        lambda: GridMap.from_occupancy_grid({"info": {"width": 0, "height": 1}, "data": []}),
        InvalidMapError,
        "info.width",
        "0",
        id="info-width",
    ),
    pytest.param(
        lambda: GridMap.from_occupancy_grid(
            {"info": {"width": 1, "height": 1, "resolution": -0.1}, "data": [0]}
        ),
        InvalidMapError,
        "info.resolution",
        "-0.1",
        id="info-resolution",
    ),
    pytest.param(  # regression (an audit): a cell centre of 3.5e308 m was inf, JSON null
        lambda: GridMap.from_occupancy_grid(
            {"info": {"width": 4, "height": 1, "resolution": 1e308}, "data": [0] * 4}
        ),
        InvalidMapError,
        "info.resolution",
        "1e+308",
        id="info-resolution-huge",
    ),
    pytest.param(
        lambda: GridMap.from_occupancy_grid(
            {"info": {"width": 1, "height": 1, "origin": {"position": {"x": 1}}}, "data": [0]}
        ),
        InvalidMapError,
        "info.origin.position.y",
        "None",
        id="info-origin",
    ),
    pytest.param(
        lambda: GridMap.from_occupancy_grid(
            {"info": {"width": 1, "height": 1}, "data": [0]}, occupied_threshold=101
        ),
        InvalidMapError,
        "occupied_threshold",
        "101",
        id="occupied-threshold",
    ),
    pytest.param(
        lambda: GridMap.from_occupancy_grid(
            {"info": {"width": 5000, "height": 5000}, "data": []}, max_cells=10**6
        ),
        MapTooLargeError,
        "cells",
        "25000000",
        id="too-large-occupancy",
    ),
    pytest.param(
        lambda: GridMap.from_json({"cells": []}),
        InvalidMapError,
        "map",
        "['cells']",
        id="json-shape",
    ),
    pytest.param(
        lambda: GridMap.from_json(["#"]), InvalidMapError, "map", "list", id="json-not-object"
    ),
    pytest.param(  # regression (an audit): the rows were read and the rest ignored
        lambda: GridMap.from_json({"width": 3, "height": 1, "obstacles": [], "rows": ["#.."]}),
        InvalidMapError,
        "map",
        "['height', 'obstacles', 'rows', 'width']",
        id="json-two-kinds",
    ),
    pytest.param(
        lambda: GridMap.from_json({"width": 2, "height": 2, "obstacles": [[0, 0], [2, 0]]}),
        InvalidMapError,
        "obstacles[1]",
        "[2, 0]",
        id="json-obstacle-outside",
    ),
    pytest.param(
        lambda: GridMap.from_json({"width": 2, "height": 2, "obstacles": "0,0"}),
        InvalidMapError,
        "obstacles",
        "'0,0'",
        id="json-obstacles-type",
    ),
    pytest.param(
        lambda: GridMap.from_json({"rows": ["#"], "resolution": "fine"}),
        InvalidMapError,
        "resolution",
        "'fine'",
        id="json-resolution",
    ),
]

ROS_IMAGE = b"P5\n2 1\n255\n\x00\xff"
ROS_META = {"resolution": 0.05, "origin": [0, 0, 0]}

ERROR_CASES += [
    pytest.param(
        lambda: GridMap.from_ros({**ROS_META, "free_thresh": 0.7}, ROS_IMAGE),
        InvalidMapError,
        "free_thresh",
        "0.7",
        id="thresh-order",
    ),
    pytest.param(
        lambda: GridMap.from_ros(
            {**ROS_META, "free_thresh": 0.5, "occupied_thresh": 0.5}, ROS_IMAGE
        ),
        InvalidMapError,
        "free_thresh",
        "0.5",
        id="thresh-equal",
    ),
    pytest.param(
        lambda: GridMap.from_ros({**ROS_META, "occupied_thresh": 1.5}, ROS_IMAGE),
        InvalidMapError,
        "occupied_thresh",
        "1.5",
        id="occupied-above-1",
    ),
    pytest.param(
        lambda: GridMap.from_ros({**ROS_META, "free_thresh": -0.1}, ROS_IMAGE),
        InvalidMapError,
        "free_thresh",
        "-0.1",
        id="free-below-0",
    ),
    pytest.param(
        lambda: GridMap.from_ros({**ROS_META, "free_thresh": "low"}, ROS_IMAGE),
        InvalidMapError,
        "free_thresh",
        "'low'",
        id="free-str",
    ),
    pytest.param(
        lambda: GridMap.from_ros({**ROS_META, "mode": "ternary"}, ROS_IMAGE),
        InvalidMapError,
        "mode",
        "'ternary'",
        id="mode",
    ),
    pytest.param(
        lambda: GridMap.from_ros({**ROS_META, "negate": 2}, ROS_IMAGE),
        InvalidMapError,
        "negate",
        "2",
        id="negate",
    ),
    pytest.param(
        lambda: GridMap.from_ros({"origin": [0, 0, 0]}, ROS_IMAGE),
        InvalidMapError,
        "resolution",
        "None",
        id="ros-no-resolution",
    ),
    pytest.param(
        lambda: GridMap.from_ros({**ROS_META, "origin": "0 0 0"}, ROS_IMAGE),
        InvalidMapError,
        "origin",
        "'0 0 0'",
        id="ros-origin",
    ),
    pytest.param(
        lambda: GridMap.from_ros(ROS_META, b"GIF89a"),
        InvalidMapError,
        "image",
        "unsupported image format",
        id="ros-image",
    ),
    pytest.param(
        lambda: GridMap.from_ros(ROS_META, "map.pgm"),
        InvalidMapError,
        "image",
        "str",
        id="ros-image-type",
    ),
    pytest.param(
        lambda: GridMap.from_ros(ROS_META, b"P5\n100 100\n255\n", max_cells=9999),
        MapTooLargeError,
        "cells",
        "10000",
        id="ros-too-large",
    ),
    # Regressions: numpy reads True beside integers as 1, and a coordinate beyond int64
    # overflowed with a message that named no field.
    pytest.param(
        lambda: GridMap.from_cells(4, 3, [(0, 0), (True, 1)]),
        InvalidMapError,
        "obstacles[1]",
        "True",
        id="cell-bool",
    ),
    # Regression: numpy's bools, too, slipped through as 1 and 0.
    pytest.param(
        lambda: GridMap.from_cells(4, 3, [(0, 0), (np.True_, 1)]),
        InvalidMapError,
        "obstacles[1]",
        "np.True_",
        id="cell-numpy-bool",
    ),
    pytest.param(
        lambda: GridMap.from_cells(4, 3, [np.array([0, 0]), np.array([True, False])]),
        InvalidMapError,
        "obstacles[1]",
        "True",
        id="cell-numpy-bool-array",
    ),
    pytest.param(
        lambda: GridMap.from_cells(4, 3, [(0, 0), np.array(1)]),
        InvalidMapError,
        "obstacles[1]",
        "array(1)",
        id="cell-0d-array",
    ),
    pytest.param(
        lambda: GridMap.from_json({"width": 4, "height": 3, "obstacles": [[10**23, 1]]}),
        InvalidMapError,
        "obstacles[0]",
        "outside the 4x3 map",
        id="cell-huge",
    ),
    pytest.param(
        lambda: GridMap.from_occupancy_grid(
            {"info": {"width": 2, "height": 2}, "data": [0, 0, 0, True]}
        ),
        InvalidMapError,
        "data[3]",
        "True",
        id="occupancy-bool",
    ),
    pytest.param(
        lambda: GridMap.from_occupancy_grid(
            {"info": {"width": 2, "height": 2}, "data": [0, 0, 0, np.True_]}
        ),
        InvalidMapError,
        "data[3]",
        "np.True_",
        id="occupancy-numpy-bool",
    ),
    # Regression: a lone surrogate (JSON allows "\ud800") failed to encode, a bare
    # UnicodeEncodeError and a 500 in the service.
    pytest.param(
        lambda: GridMap.from_rows(["..", ".\ud800"]),
        InvalidMapError,
        "rows[1]",
        "unknown character '\\ud800' at column 1",
        id="rows-surrogate",
    ),
]


@pytest.mark.parametrize(("make", "exc", "field", "text"), ERROR_CASES)
def test_errors_name_field_and_value(
    make: Any, exc: type[Exception], field: str, text: str
) -> None:
    with pytest.raises(exc) as info:
        make()
    err = info.value
    assert type(err) is exc
    assert err.field == field  # type: ignore[attr-defined]
    assert text in err.message  # type: ignore[attr-defined]
    assert text in str(err)


def test_too_large_message_names_count_and_limit() -> None:
    with pytest.raises(MapTooLargeError) as info:
        GridMap.from_cells(300, 200, [], max_cells=50_000)
    assert info.value.value == 60_000
    assert "60000" in info.value.message and "50000" in info.value.message
    assert DEFAULT_MAX_CELLS == 4096 * 4096 * 4


def test_ragged_message_says_expected_and_got() -> None:
    with pytest.raises(InvalidMapError) as info:
        GridMap.from_rows(["....", "....", "..."])
    assert "has length 3, expected 4" in info.value.message
    assert info.value.value == "..."


def test_text_and_json_files_may_start_with_a_byte_order_mark(tmp_path: Path) -> None:
    # Regression: the mark counted as a column of row 0 ("rows[1] has length 4, expected 5").
    (tmp_path / "bom.txt").write_bytes(b"\xef\xbb\xbf..#\n...\n")
    assert GridMap.load(tmp_path / "bom.txt").to_rows() == ["..#", "..."]
    (tmp_path / "bom.json").write_bytes(b'\xef\xbb\xbf{"rows": ["#."]}')
    assert GridMap.load(tmp_path / "bom.json").to_rows() == ["#."]


def test_file_errors(tmp_path: Path) -> None:
    (tmp_path / "m.bmp").write_bytes(b"BM")
    with pytest.raises(InvalidMapError) as info:
        GridMap.load(tmp_path / "m.bmp")
    assert info.value.field == "path" and "'.bmp'" in info.value.message
    (tmp_path / "bad.json").write_text("{nope")
    with pytest.raises(InvalidMapError) as info:
        GridMap.load(tmp_path / "bad.json")
    assert info.value.field == "path"
    (tmp_path / "m.yaml").write_text("image: nowhere.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    with pytest.raises(InvalidMapError) as info:
        GridMap.load(tmp_path / "m.yaml")
    assert info.value.field == "image" and "'nowhere.pgm'" in info.value.message
    (tmp_path / "noimg.yaml").write_text("resolution: 0.1\n")
    with pytest.raises(InvalidMapError) as info:
        GridMap.from_ros_yaml(tmp_path / "noimg.yaml")
    assert info.value.field == "image" and "None" in info.value.message
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(InvalidMapError) as info:
        GridMap.from_ros_yaml(tmp_path / "list.yaml")
    assert info.value.field == "path"
    (tmp_path / "broken.yaml").write_text("image: [unclosed\n")
    with pytest.raises(InvalidMapError) as info:
        GridMap.from_ros_yaml(tmp_path / "broken.yaml")
    assert info.value.field == "path"


# ---------------------------------------------------------------- queries


def test_cell_queries_and_bounds() -> None:
    g = GridMap.from_rows(["#...", "...."])
    assert g.in_bounds((3, 1)) and not g.in_bounds((4, 1)) and not g.in_bounds((-1, 0))
    assert g.in_bounds((np.int64(0), np.int32(0)))
    assert g.cell_to_world((np.int64(1), np.uint8(0))) == g.cell_to_world((1, 0))
    assert g.is_blocked(np.array([1, 0])) == g.is_blocked((1, 0))
    for cell in [(4, 0), (0, 2), (-1, 0)]:
        with pytest.raises(OutOfBoundsError) as info:
            g.is_blocked(cell)
        assert info.value.field == "cell" and str(cell) in info.value.message
        assert "4x2" in info.value.message
        with pytest.raises(OutOfBoundsError):
            g.cell_to_world(cell)
    for bad in [(0.5, 0), (0,), "ab", (True, 0), (np.True_, 0), np.array(1)]:
        for query in (g.in_bounds, g.is_blocked, g.cell_to_world):
            with pytest.raises(InvalidParameterError) as pinfo:
                query(bad)  # type: ignore[arg-type]
            assert pinfo.value.field == "cell"


def test_world_conversions_without_resolution_use_one() -> None:
    g = GridMap.from_rows(["...", "..."], origin=(10.0, -5.0, 1.2))  # yaw is ignored
    assert g.cell_to_world((2, 1)) == (12.5, -3.5)
    assert g.world_to_cell((12.99, -3.01)) == (2, 1)
    assert g.world_to_cell((10.0, -5.0)) == (0, 0)
    for bad in [(float("nan"), 0.0), (1.0,), "xy", np.array(1.0)]:
        with pytest.raises(OutOfBoundsError) as info:
            g.world_to_cell(bad)  # type: ignore[arg-type]
        assert info.value.field == "point"


@pytest.mark.parametrize("resolution", [0.05, 0.1, 0.3, 1.0, 2.5])
def test_cell_centre_round_trips(resolution: float) -> None:
    g = GridMap.from_cells(7, 5, [], resolution=resolution, origin=(-0.35, 1.7, 0.0))
    for x in range(7):
        for y in range(5):
            assert g.world_to_cell(g.cell_to_world((x, y))) == (x, y)


# ---------------------------------------------------------------- identity


def test_repr_eq_hash() -> None:
    rng = np.random.default_rng(3)
    arr = np.zeros(1600, dtype=bool)
    arr[rng.choice(1600, size=312, replace=False)] = True
    g = GridMap.from_array(arr.reshape(40, 40), resolution=0.05)
    assert repr(g) == "GridMap(40x40, 312 blocked, resolution=0.05)"
    assert repr(GridMap.from_rows(["#."])) == "GridMap(2x1, 1 blocked, resolution=None)"
    same = GridMap.from_rows(g.to_rows(), resolution=0.05)
    assert g == same and hash(g) == hash(same) and g.digest == same.digest
    assert g != GridMap.from_rows(g.to_rows(), resolution=0.1)
    assert g != GridMap.from_rows(g.to_rows(), resolution=0.05, origin=(0, 0, 0.1))
    assert g != GridMap.from_rows(g.to_rows())
    assert g != "not a map"
    assert GridMap.from_rows(["."], origin=(-0.0, 0, 0)) == GridMap.from_rows(["."])


def test_digest_distinguishes_everything() -> None:
    base = GridMap.from_rows(["#.", ".."], resolution=0.5, origin=(1, 2, 0))
    variants = [
        GridMap.from_rows([".#", ".."], resolution=0.5, origin=(1, 2, 0)),
        GridMap.from_rows(["#...."], resolution=0.5, origin=(1, 2, 0)),  # same packed bits
        GridMap.from_rows(["#.", ".."], origin=(1, 2, 0)),
        GridMap.from_rows(["#.", ".."], resolution=0.25, origin=(1, 2, 0)),
        GridMap.from_rows(["#.", ".."], resolution=0.5, origin=(1, 2, 0.1)),
        GridMap.from_rows(["#.", ".."], resolution=0.5, origin=(2, 1, 0)),
    ]
    digests = {base.digest} | {v.digest for v in variants}
    assert len(digests) == len(variants) + 1
    assert all(len(d) == 64 and int(d, 16) >= 0 for d in digests)


def test_digest_is_stable_across_processes() -> None:
    rows = ["#..#", ".##.", "...."]
    g = GridMap.from_rows(rows, resolution=0.05, origin=(1.5, -2.0, 0.25))
    code = (
        "from planner_core.grid import GridMap;"
        f"print(GridMap.from_rows({rows!r}, resolution=0.05, origin=(1.5, -2.0, 0.25)).digest)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
        env={"PYTHONHASHSEED": "123", "PATH": ""},
    )
    assert out.stdout.strip() == g.digest


def test_immutable_and_copyable() -> None:
    g = GridMap.from_rows(["#.", ".#"], resolution=0.1, origin=(1, 2, 3))
    with pytest.raises(AttributeError):
        g.resolution = 0.2  # type: ignore[misc]
    with pytest.raises(AttributeError):
        g._blocked = np.zeros((2, 2), dtype=bool)
    with pytest.raises(AttributeError):
        del g._origin
    assert copy.copy(g) is g and copy.deepcopy(g) is g
    back = pickle.loads(pickle.dumps(g))
    assert back == g and back.digest == g.digest
    assert not back.blocked.flags.writeable
    # Regression: the array handed out owned its data, so numpy let it be made writeable;
    # then it was a view, and its base (the owner) could be.
    for m in (g, back, GridMap.from_array(np.zeros((2, 2), dtype=bool))):
        arr = m.blocked
        while isinstance(arr, np.ndarray):
            with pytest.raises(ValueError, match="WRITEABLE"):
                arr.setflags(write=True)
            arr = arr.base
    # The map holds its own copy, whatever the layout of the array it was built from.
    src = np.zeros((4, 3), dtype=bool).T
    m = GridMap(src)
    src[0, 0] = True
    assert not m.blocked[0, 0] and m.blocked.flags.c_contiguous and m.shape == (3, 4)


# ---------------------------------------------------------------- round trip property


@settings(max_examples=150, deadline=None)
@given(
    blocked=hnp.arrays(np.bool_, hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=24)),
    resolution=st.none() | st.floats(min_value=1e-6, max_value=1e3),
    origin=st.tuples(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6), st.floats(-math.pi, math.pi)),
)
def test_round_trip_property(
    blocked: np.ndarray, resolution: float | None, origin: tuple[float, float, float]
) -> None:
    g = GridMap.from_array(blocked, resolution=resolution, origin=origin)
    np.testing.assert_array_equal(g.blocked, blocked)
    via_rows = GridMap.from_rows(g.to_rows(), resolution=resolution, origin=origin)
    via_json = GridMap.from_json(json.loads(json.dumps(g.to_dict())))
    via_cells = GridMap.from_cells(
        g.width,
        g.height,
        map(tuple, g.to_dict()["obstacles"]),
        resolution=resolution,
        origin=origin,
    )
    for other in (via_rows, via_json, via_cells):
        assert other == g
        assert other.digest == g.digest
        np.testing.assert_array_equal(other.blocked, blocked)
    assert via_json.resolution == resolution
    assert via_json.to_rows() == g.to_rows()
