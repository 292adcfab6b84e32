"""The static map: an immutable grid of blocked and free cells.

Conventions
-----------
- A cell is ``(x, y)`` = (column, row), 0-based. Arrays are indexed ``[y, x]`` with shape
  ``(height, width)``.
- **Row 0 is y = 0.** In a ``rows`` map (list of strings) the first string is y = 0; in an
  OccupancyGrid ``data`` is row-major with row 0 at y = 0 (the bottom of the world, as in
  ROS ``nav_msgs/OccupancyGrid``).
- **ROS map images are flipped on load**: the top image row becomes y = height - 1, as
  ``map_server`` and Nav2 do, so the picture's bottom-left pixel is cell (0, 0) at the
  map origin.
- World coordinates (metres) follow Nav2's ``Costmap2D``: ``cell = floor((w - origin) /
  resolution)``, cell centre ``origin + (cell + 0.5) * resolution``. The origin yaw is
  stored but ignored by these conversions, as Nav2 ignores it. Without a resolution the
  conversions use 1.0 (one unit per cell).

ROS ``map_server`` semantics (:meth:`GridMap.from_ros`)
-------------------------------------------------------
Each pixel's shade is the mean of its R, G, B samples (grey counts three times) divided
by the image's maximum value (255, 65535 or the PGM maxval). In ``trinary`` mode an alpha
channel is averaged in as a fourth sample, exactly as Nav2's ``map_io`` does. The
occupancy is ``p = 1 - shade`` (``negate: 0``) or ``p = shade`` (``negate: 1``), then

- ``trinary`` (default): ``p > occupied_thresh`` occupied, ``p < free_thresh`` free,
  otherwise unknown;
- ``scale``: a pixel that is not fully opaque is unknown; otherwise ``p >
  occupied_thresh`` occupied, everything else free (map_server turns the band between the
  thresholds into a graded cost, which this binary planner does not model);
- ``raw``: the pixel value ``round(shade * 255)`` is the occupancy percentage 0..100 and
  anything above 100 (e.g. 255) is unknown; ``negate`` is ignored as in Nav2; a value is
  occupied when ``value / 100 > occupied_thresh``, the same test as the other modes.

An OccupancyGrid's ``data`` (:meth:`GridMap.from_occupancy_grid`) is read with
map_saver's rule instead, ``value >= occupied_threshold``, so that a map saved by
map_saver and loaded back blocks the cells it blocked.

Unknown cells are blocked unless ``unknown_blocked=False``. Defaults: ``negate 0``,
``occupied_thresh 0.65``, ``free_thresh 0.196``.
"""

from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import re
import stat
import struct
from collections.abc import Iterable, Mapping, Sequence
from itertools import chain
from pathlib import Path
from typing import Any, Final, NoReturn, TypeAlias, TypeGuard

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

from planner_core._images import decode_image
from planner_core._values import is_finite, is_int, is_number
from planner_core.errors import (
    InvalidMapError,
    InvalidParameterError,
    MapTooLargeError,
    OutOfBoundsError,
    shown,
)

__all__ = ["DEFAULT_MAX_CELLS", "MAX_RESOLUTION", "Cell", "GridMap", "Origin"]

DEFAULT_MAX_CELLS: Final = 4096 * 4096 * 4
"""Largest map accepted by default (cells)."""

MAX_RESOLUTION: Final = 1e6
"""Largest resolution accepted (metres/cell): every cell centre stays finite in metres."""

Cell: TypeAlias = tuple[int, int]
Origin: TypeAlias = tuple[float, float, float]

_ROS_MODES: Final = ("trinary", "scale", "raw")
_DIGEST_TAG: Final = b"planner_core.GridMap/v1\0"


# ---------------------------------------------------------------------------- validation


def _bad(message: str, field: str, value: object) -> NoReturn:
    raise InvalidMapError(message, field=field, value=value)


def _check_resolution(value: object, field: str = "resolution") -> float | None:
    if value is None:
        return None
    # Bounded so that every cell centre of the largest map is a finite number of metres.
    if not is_finite(value) or not 0 < value <= MAX_RESOLUTION:
        _bad(
            f"{field} must be a number in (0, {MAX_RESOLUTION:g}] metres/cell, "
            f"got {shown(value)}",
            field, value,
        )  # fmt: skip
    return float(value)


# The most bytes a file may hold per cell of the largest map it may describe, plus a
# fixed allowance: a .txt takes ~1 byte a cell, a JSON obstacle list ~14 (compact), an
# ASCII PGM pixel up to 6 and a PNG's 16-bit RGBA pixel 8. It bounds what is read into
# memory before the map's size can be checked (a symlink to /dev/zero, a log named .txt).
_TEXT_BYTES_PER_CELL: Final = {".txt": 4, ".json": 16}
_IMAGE_BYTES_PER_CELL: Final = 8
_SLACK_BYTES: Final = 1 << 20


def _read_bytes(path: Path, limit: int, field: str = "path") -> bytes:
    with path.open("rb") as f:
        info = os.fstat(f.fileno())
        if stat.S_ISREG(info.st_mode):
            size = info.st_size
            data = f.read() if size <= limit else b""
        else:
            # A device or a pipe has no size: read in pieces, up to one past the limit.
            pieces, size = [], 0
            while size <= limit and (piece := f.read(min(_SLACK_BYTES, limit + 1 - size))):
                pieces.append(piece)
                size += len(piece)
            data = b"".join(pieces)
    if size > limit:
        _bad(f"{str(path)!r} is larger than {limit} bytes, more than any map it could hold "
             "within max_cells", field, str(path))  # fmt: skip
    return data


# What str.splitlines() breaks at besides LF, CRLF and CR.
_OTHER_LINE_BREAKS: Final = ("\x0b", "\x0c", "\x1c", "\x1d", "\x1e", "\x85", "\u2028", "\u2029")
# A decimal number as text. PyYAML reads YAML 1.1, whose floats need a dot: "5e-2" stays a
# string there, where map_server's yaml-cpp converts it when asked for a double.
_DECIMAL = re.compile(r"[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?")
_YAML_NUMBERS: Final = ("resolution", "origin", "occupied_thresh", "free_thresh")


def _as_yaml_cpp_reads(meta: Mapping[Any, Any]) -> dict[Any, Any]:
    """``meta`` with its numeric map_server fields given as text turned into numbers;
    every other field (``image: 1e5`` names a file) as PyYAML read it."""

    def number(v: object) -> object:  # through an origin's list or pose mapping
        if isinstance(v, list):
            return [number(x) for x in v]
        if isinstance(v, dict):
            return {k: number(x) for k, x in v.items()}
        return float(v) if isinstance(v, str) and _DECIMAL.fullmatch(v.strip()) else v

    return {k: number(v) if k in _YAML_NUMBERS else v for k, v in meta.items()}


class _UniqueKeys(yaml.SafeLoader):
    """PyYAML's safe loader, refusing a key given twice in one mapping: PyYAML keeps the
    last, so a file with two ``image:`` lines was read as one of two maps."""


def _unique_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":
            # "<<: *base": its keys may be overridden, as YAML allows; a second "<<" is a
            # duplicate like any other (the later one won: which of two maps?).
            key: Any = "<<"
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, "duplicate key '<<'", key_node.start_mark
                )
            seen.add(key)
            continue
        key = loader.construct_object(key_node)
        try:
            tagged = (type(key), key)  # 1 and 1.0 are two keys in YAML
            repeated = tagged in seen
        except TypeError:  # an unhashable key: construct_mapping names it
            continue
        if repeated:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
        seen.add(tagged)
    return loader.construct_mapping(node)


_UniqueKeys.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def _read_text(path: Path, limit: int) -> str:
    data = _read_bytes(path, limit)
    try:
        # utf-8-sig: a byte-order mark (Windows editors write one) is not a column
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        where = f"{exc.reason} at byte {exc.start}"
        _bad(f"{str(path)!r} is not UTF-8 text ({where})", "path", str(path))


def _is_vector(value: object) -> TypeGuard[Sequence[Any] | NDArray[Any]]:
    """Whether ``value`` can hold a pair or triple of numbers: a list, a tuple or a 1-d
    array, not a string, nor a 0-d array (which has no ``len()``)."""
    if isinstance(value, np.ndarray):
        return value.ndim == 1
    return isinstance(value, Sequence) and not isinstance(value, str | bytes)


def _check_origin(value: object, field: str = "origin") -> Origin:
    if isinstance(value, Mapping):
        return _origin_from_pose(value, field)
    if not _is_vector(value):
        _bad(f"{field} must be [x, y, yaw] (metres, radians), got {shown(value)}", field, value)
    items = list(value)
    if len(items) not in (2, 3) or not all(is_number(v) for v in items):
        _bad(f"{field} must be [x, y, yaw] (metres, radians), got {shown(value)}", field, value)
    if not all(is_finite(v) for v in items):
        _bad(f"{field} must be finite, got {shown(value)}", field, value)
    floats = [float(v) for v in items] + [0.0] * (3 - len(items))
    # + 0.0 turns -0.0 into 0.0 so that equal maps have equal digests.
    return (floats[0] + 0.0, floats[1] + 0.0, floats[2] + 0.0)


def _origin_from_pose(pose: Mapping[str, Any], field: str) -> Origin:
    position = pose.get("position")
    if not isinstance(position, Mapping):
        _bad(
            f"{field}.position must be a mapping with x and y, got {shown(position)}",
            f"{field}.position",
            position,
        )
    coords = []
    for key in ("x", "y"):
        v = position.get(key)
        if not is_finite(v):
            _bad(
                f"{field}.position.{key} must be a finite number, got {shown(v)}",
                f"{field}.position.{key}",
                v,
            )
        coords.append(float(v) + 0.0)
    yaw = 0.0
    orientation = pose.get("orientation")
    if orientation is not None:
        if not isinstance(orientation, Mapping):
            _bad(
                f"{field}.orientation must be a quaternion mapping, got {shown(orientation)}",
                f"{field}.orientation",
                orientation,
            )
        q = []
        for key, default in (("x", 0.0), ("y", 0.0), ("z", 0.0), ("w", 1.0)):
            v = orientation.get(key, default)
            if not is_finite(v):
                _bad(
                    f"{field}.orientation.{key} must be a finite number, got {shown(v)}",
                    f"{field}.orientation.{key}",
                    v,
                )
            q.append(float(v))
        # Scaled by its largest component first: huge finite components (1e200) would
        # overflow to inf - inf = NaN. The form below does not need a unit quaternion.
        scale = max(abs(v) for v in q)
        if scale == 0.0:
            _bad(
                f"{field}.orientation is the zero quaternion, which is no rotation",
                f"{field}.orientation",
                orientation,
            )
        qx, qy, qz, qw = (v / scale for v in q)
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), qw * qw + qx * qx - qy * qy - qz * qz) + 0.0
    return (coords[0], coords[1], yaw)


def _check_max_cells(max_cells: object) -> int:
    if not is_int(max_cells) or int(max_cells) <= 0:
        raise InvalidParameterError(
            f"max_cells must be a positive integer, got {shown(max_cells)}",
            field="max_cells",
            value=max_cells,
        )
    return int(max_cells)


def _check_size(width: int, height: int, max_cells: int) -> None:
    n = width * height
    if n > max_cells:
        raise MapTooLargeError(
            f"map of {shown(width)}x{shown(height)} = {shown(n)} cells is more than the limit "
            f"of {shown(max_cells)} cells",
            field="cells",
            value=n,
        )


def _check_dim(value: object, field: str) -> int:
    if not is_int(value) or int(value) <= 0:
        _bad(f"{field} must be a positive integer, got {shown(value)}", field, value)
    return int(value)


def _check_unit_interval(value: object, field: str) -> float:
    if not is_number(value) or not 0 <= value <= 1:  # not float(value): it may overflow
        _bad(f"{field} must be a number in [0, 1], got {shown(value)}", field, value)
    return float(value)


_BOOL_TYPES: Final = frozenset({bool, np.bool_})


def _has_bool(items: object) -> bool:
    """Whether a list (of pairs) holds a bool, Python's or numpy's, which numpy would take
    for 0 or 1 beside integers."""
    if isinstance(items, np.ndarray):
        return bool(items.dtype == np.bool_)
    # set(map(type, ...)) runs in C: ~10x faster than a loop over 16M occupancy values
    kinds = set(map(type, items))  # type: ignore[call-overload]
    if not kinds.isdisjoint(_BOOL_TYPES):
        return True
    if np.ndarray in kinds and any(
        item.dtype == np.bool_
        for item in items  # type: ignore[attr-defined]
        if isinstance(item, np.ndarray)
    ):
        return True
    if not kinds & {list, tuple}:
        return False
    pairs = (item for item in items if isinstance(item, list | tuple))  # type: ignore[attr-defined]
    return not _BOOL_TYPES.isdisjoint(set(map(type, chain.from_iterable(pairs))))


def _cell_of(cell: object, field: str) -> Cell:
    if not _is_vector(cell) or len(cell) != 2 or not all(is_int(v) for v in cell):
        raise InvalidParameterError(
            f"{field} must be an (x, y) pair of integers, got {shown(cell)}",
            field=field,
            value=cell,
        )
    return (int(cell[0]), int(cell[1]))


# ---------------------------------------------------------------------------- the map


class GridMap:
    """An immutable occupancy grid: which cells are blocked.

    Build one with a ``from_*`` constructor or :meth:`load`; ``GridMap(blocked, ...)`` is
    :meth:`from_array`. The blocked array is a private read-only copy.

    Parameters
    ----------
    blocked : array_like of bool, shape (height, width)
        True where the cell is blocked, indexed ``[y, x]``; row 0 is y = 0.
    resolution : float, optional
        Metres per cell (finite, > 0), or None for a map without scale.
    origin : (float, float, float)
        World pose (x metres, y metres, yaw radians) of the corner of cell (0, 0).
    max_cells : int
        Refuse maps with more cells than this.

    Examples
    --------
    >>> g = GridMap.from_rows(["..#", "..."], resolution=0.5)
    >>> g.is_blocked((2, 0)), g.cell_to_world((2, 0))
    (True, (1.25, 0.25))
    """

    __slots__ = ("_blocked", "_resolution", "_origin", "_digest", "_edges")

    _blocked: NDArray[np.bool_]
    _resolution: float | None
    _origin: Origin
    _digest: str | None
    _edges: cKDTree | None

    def __init__(
        self,
        blocked: ArrayLike,
        *,
        resolution: float | None = None,
        origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
        max_cells: int = DEFAULT_MAX_CELLS,
    ) -> None:
        limit = _check_max_cells(max_cells)
        arr = _bool_array(blocked, limit)
        self._init(arr, _check_resolution(resolution), _check_origin(origin))

    def _init(self, blocked: NDArray[np.bool_], resolution: float | None, origin: Origin) -> None:
        """Set the state from a boolean array of any layout (copied, in C order, into
        read-only memory: the caller may keep and change its own)."""
        # Held in an immutable bytes object: numpy lets an array that owns its data be made
        # writeable again (through ``blocked.base`` too), an array over bytes never.
        frozen = np.frombuffer(blocked.tobytes(), dtype=np.bool_).reshape(blocked.shape)
        object.__setattr__(self, "_blocked", frozen)
        object.__setattr__(self, "_resolution", resolution)
        object.__setattr__(self, "_origin", origin)
        object.__setattr__(self, "_digest", None)
        object.__setattr__(self, "_edges", None)

    @classmethod
    def _from_owned(
        cls, owned: NDArray[np.bool_], resolution: float | None, origin: Origin
    ) -> GridMap:
        self = cls.__new__(cls)
        self._init(np.asarray(owned, dtype=np.bool_), resolution, origin)
        return self

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"GridMap is immutable (cannot set {name!r})")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"GridMap is immutable (cannot delete {name!r})")

    def __reduce__(self) -> tuple[Any, ...]:
        return (_rebuild, (self.to_rows(), self._resolution, self._origin))

    def __copy__(self) -> GridMap:
        return self

    def __deepcopy__(self, memo: dict[int, object]) -> GridMap:
        return self

    # ------------------------------------------------------------------ constructors

    @classmethod
    def from_array(
        cls,
        blocked: ArrayLike,
        *,
        resolution: float | None = None,
        origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
        max_cells: int = DEFAULT_MAX_CELLS,
    ) -> GridMap:
        """Build a map from a boolean array.

        Parameters
        ----------
        blocked : array_like, shape (height, width)
            Bool, or integers/floats that are all 0 or 1; True/1 = blocked. Indexed
            ``[y, x]``, row 0 is y = 0. Copied, never modified.
        resolution : float, optional
            Metres per cell (> 0), or None.
        origin : (float, float, float)
            (x metres, y metres, yaw radians) of the corner of cell (0, 0).
        max_cells : int
            Maximum ``width * height``.

        Returns
        -------
        GridMap

        Raises
        ------
        InvalidMapError
            ``field="blocked"`` (not 2-D, not bool-like), ``"height"``/``"width"`` (empty),
            ``"resolution"``, ``"origin"``.
        MapTooLargeError
            ``field="cells"``.
        """
        return cls(blocked, resolution=resolution, origin=origin, max_cells=max_cells)

    @classmethod
    def from_rows(
        cls,
        rows: Sequence[str],
        *,
        resolution: float | None = None,
        origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
        max_cells: int = DEFAULT_MAX_CELLS,
    ) -> GridMap:
        """Build a map from text rows: ``#`` blocked, ``.`` free.

        Parameters
        ----------
        rows : sequence of str
            One string per row, all the same length; ``rows[0]`` is y = 0 and character
            ``x`` of ``rows[y]`` is cell (x, y).
        resolution : float, optional
            Metres per cell (> 0), or None.
        origin : (float, float, float)
            (x metres, y metres, yaw radians) of the corner of cell (0, 0).
        max_cells : int
            Maximum ``width * height``.

        Returns
        -------
        GridMap

        Raises
        ------
        InvalidMapError
            ``field="rows"`` (not a list of str, no rows), ``"rows[i]"`` (not a str, empty,
            ragged, unknown character: the first of these in row order).
        MapTooLargeError
            ``field="cells"``.
        """
        limit = _check_max_cells(max_cells)
        res, org = _check_resolution(resolution), _check_origin(origin)
        return cls._from_owned(_parse_rows(rows, limit), res, org)

    @classmethod
    def from_cells(
        cls,
        width: int,
        height: int,
        blocked: Iterable[tuple[int, int]],
        *,
        resolution: float | None = None,
        origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
        max_cells: int = DEFAULT_MAX_CELLS,
    ) -> GridMap:
        """Build a ``width`` x ``height`` map with the listed cells blocked.

        Parameters
        ----------
        width, height : int
            Map size in cells (> 0).
        blocked : iterable of (int, int)
            Blocked cells ``(x, y)``; duplicates are allowed.
        resolution : float, optional
            Metres per cell (> 0), or None.
        origin : (float, float, float)
            (x metres, y metres, yaw radians) of the corner of cell (0, 0).
        max_cells : int
            Maximum ``width * height``.

        Returns
        -------
        GridMap

        Raises
        ------
        InvalidMapError
            ``field="width"``/``"height"`` (not a positive int), ``"obstacles"`` (not a list),
            ``"obstacles[i]"`` (not an integer pair, or outside the map).
        MapTooLargeError
            ``field="cells"``.
        """
        limit = _check_max_cells(max_cells)
        w, h = _check_dim(width, "width"), _check_dim(height, "height")
        res, org = _check_resolution(resolution), _check_origin(origin)
        _check_size(w, h, limit)
        grid = np.zeros((h, w), dtype=np.bool_)
        xs, ys = _parse_cells(blocked, w, h, "obstacles")
        grid[ys, xs] = True
        return cls._from_owned(grid, res, org)

    @classmethod
    def from_occupancy_grid(
        cls,
        msg: Mapping[str, Any],
        *,
        unknown_blocked: bool = True,
        occupied_threshold: int = 65,
        resolution: float | None = None,
        origin: tuple[float, float, float] | None = None,
        max_cells: int = DEFAULT_MAX_CELLS,
    ) -> GridMap:
        """Build a map from a ``nav_msgs/OccupancyGrid``-shaped mapping.

        Parameters
        ----------
        msg : mapping
            ``{"info": {"width", "height", "resolution", "origin"}, "data": [...]}``.
            ``data`` is row-major, length ``width * height``, row 0 at y = 0; values -1
            (unknown) or 0..100 (occupancy percent). ``origin`` is ``[x, y, yaw]`` or a
            ROS pose ``{"position": {"x", "y"}, "orientation": {"x", "y", "z", "w"}}``
            (yaw from the quaternion). ``resolution`` may be missing or null.
        unknown_blocked : bool
            Whether -1 cells are blocked.
        occupied_threshold : int
            Cells with ``value >= occupied_threshold`` (0..100) are blocked, the rule of
            map_saver (whose ``occupied_thresh`` is 65 by default).
        resolution : float, optional
            Overrides ``info.resolution`` when given.
        origin : (float, float, float), optional
            Overrides ``info.origin`` when given.
        max_cells : int
            Maximum ``width * height``.

        Returns
        -------
        GridMap

        Raises
        ------
        InvalidMapError
            ``field="info"``, ``"info.width"``/``"info.height"``, ``"info.resolution"``,
            ``"info.origin"``, ``"data"`` (wrong type or length), ``"data[i]"`` (not an
            integer in -1..100), ``"occupied_threshold"``.
        MapTooLargeError
            ``field="cells"``.
        """
        limit = _check_max_cells(max_cells)
        if not isinstance(msg, Mapping):
            _bad(f"occupancy grid must be a mapping, got {type(msg).__name__}", "msg", msg)
        info = msg.get("info")
        if not isinstance(info, Mapping):
            _bad(f"info must be a mapping with width and height, got {shown(info)}", "info", info)
        w = _check_dim(info.get("width"), "info.width")
        h = _check_dim(info.get("height"), "info.height")
        if not is_int(occupied_threshold) or not 0 <= occupied_threshold <= 100:
            _bad(
                f"occupied_threshold must be an integer in 0..100, got {shown(occupied_threshold)}",
                "occupied_threshold",
                occupied_threshold,
            )
        res = (
            _check_resolution(resolution)
            if resolution is not None
            else _check_resolution(info.get("resolution"), "info.resolution")
        )
        if origin is not None:
            org = _check_origin(origin)
        else:
            raw_origin = info.get("origin")
            org = (
                (0.0, 0.0, 0.0) if raw_origin is None else _check_origin(raw_origin, "info.origin")
            )
        _check_size(w, h, limit)
        values = _occupancy_values(msg.get("data"), w * h)
        unknown = values == -1
        grid = (values >= occupied_threshold) | (unknown & bool(unknown_blocked))
        return cls._from_owned(grid.reshape(h, w), res, org)

    @classmethod
    def from_ros(
        cls,
        meta: Mapping[str, Any],
        image: bytes,
        *,
        unknown_blocked: bool = True,
        resolution: float | None = None,
        origin: tuple[float, float, float] | None = None,
        max_cells: int = DEFAULT_MAX_CELLS,
    ) -> GridMap:
        """Build a map from ROS ``map_server`` YAML fields and the image bytes.

        See the module docstring for the exact pixel rules; the top image row becomes
        y = height - 1.

        Parameters
        ----------
        meta : mapping
            The YAML fields: ``resolution`` (metres/pixel, required unless given as a
            keyword), ``origin`` ([x, y, yaw], default [0, 0, 0]), ``negate`` (0/1 or
            false/true, default 0), ``occupied_thresh`` (default 0.65), ``free_thresh``
            (default 0.196), ``mode`` (``trinary``/``scale``/``raw``, default
            ``trinary``). ``image`` is not read here.
        image : bytes
            The PGM (P2/P5) or PNG file named by ``meta["image"]``.
        unknown_blocked : bool
            Whether unknown cells are blocked.
        resolution : float, optional
            Overrides ``meta["resolution"]``.
        origin : (float, float, float), optional
            Overrides ``meta["origin"]``.
        max_cells : int
            Maximum pixel count (checked before the pixels are decoded).

        Returns
        -------
        GridMap

        Raises
        ------
        InvalidMapError
            ``field="resolution"``, ``"origin"``, ``"negate"``, ``"occupied_thresh"``,
            ``"free_thresh"`` (outside [0, 1] or ``free_thresh >= occupied_thresh``),
            ``"mode"``, ``"image"`` (corrupt or unsupported image).
        MapTooLargeError
            ``field="cells"``.
        """
        limit = _check_max_cells(max_cells)
        if not isinstance(meta, Mapping):
            _bad(f"ROS map metadata must be a mapping, got {type(meta).__name__}", "meta", meta)
        if resolution is not None:
            res = _check_resolution(resolution)
        elif meta.get("resolution") is None:
            _bad("resolution (metres/pixel) is required in a ROS map, got None", "resolution", None)
        else:
            res = _check_resolution(meta["resolution"])
        org = _check_origin(origin if origin is not None else meta.get("origin", (0, 0, 0)))
        negate = meta.get("negate", 0)
        # true/false too: Nav2's map_server reads negate as an int, else as a bool.
        if negate not in (0, 1) or isinstance(negate, float):
            _bad(f"negate must be 0 or 1, got {shown(negate)}", "negate", negate)
        occ_th = _check_unit_interval(meta.get("occupied_thresh", 0.65), "occupied_thresh")
        free_th = _check_unit_interval(meta.get("free_thresh", 0.196), "free_thresh")
        if free_th >= occ_th:
            _bad(
                f"free_thresh {shown(free_th)} must be less than occupied_thresh {shown(occ_th)}",
                "free_thresh",
                free_th,
            )
        mode = meta.get("mode", "trinary")
        if mode not in _ROS_MODES:
            _bad(f"mode must be one of {', '.join(_ROS_MODES)}, got {shown(mode)}", "mode", mode)
        if not isinstance(image, bytes | bytearray | memoryview):
            _bad(
                f"image must be the image file's bytes, got {type(image).__name__}",
                "image",
                type(image).__name__,
            )

        img = decode_image(bytes(image), max_pixels=limit)
        grid = _ros_blocked(
            img.pixels,
            img.maxval,
            img.has_alpha,
            mode,
            bool(negate),
            occ_th,
            free_th,
            bool(unknown_blocked),
        )
        # Top image row is y = height - 1.
        return cls._from_owned(grid[::-1], res, org)

    @classmethod
    def from_ros_yaml(
        cls,
        path: str | os.PathLike[str],
        *,
        unknown_blocked: bool = True,
        resolution: float | None = None,
        origin: tuple[float, float, float] | None = None,
        max_cells: int = DEFAULT_MAX_CELLS,
    ) -> GridMap:
        """Load a ROS ``map_server`` map: the YAML file and the image it names.

        Parameters
        ----------
        path : str or os.PathLike
            The YAML file. Its ``image`` is resolved relative to the YAML's directory
            (absolute paths are used as they are).
        unknown_blocked, resolution, origin, max_cells
            As in :meth:`from_ros`.

        Returns
        -------
        GridMap

        Raises
        ------
        FileNotFoundError
            The YAML file does not exist.
        InvalidMapError
            ``field="path"`` (over 1 MiB, not UTF-8 text, not valid YAML, not a YAML
            mapping), ``"image"`` (missing, unreadable, or more than 8 bytes a cell of
            ``max_cells`` plus 1 MiB), plus everything :meth:`from_ros` raises.
        """
        yaml_path = Path(path)
        # A map_server YAML is a few lines; the image holds the cells.
        text = _read_text(yaml_path, _SLACK_BYTES)
        try:
            meta = yaml.load(text, Loader=_UniqueKeys)  # noqa: S506 (a SafeLoader)
        # ValueError: an int too long for Python to convert; RecursionError: deep nesting
        except (yaml.YAMLError, ValueError, RecursionError) as exc:
            _bad(f"{str(yaml_path)!r} is not valid YAML: {exc}", "path", str(yaml_path))
        if not isinstance(meta, Mapping):
            _bad(
                f"{str(yaml_path)!r} must hold a YAML mapping of map_server fields",
                "path",
                str(yaml_path),
            )
        meta = _as_yaml_cpp_reads(meta)
        name = meta.get("image")
        if not isinstance(name, str) or not name:
            _bad(f"image must name the map image file, got {name!r}", "image", name)
        image_path = yaml_path.parent / name
        try:
            data = _read_bytes(
                image_path, _IMAGE_BYTES_PER_CELL * max_cells + _SLACK_BYTES, "image"
            )
        except OSError as exc:
            _bad(f"cannot read image {name!r} ({exc.strerror})", "image", name)
        return cls.from_ros(
            meta,
            data,
            unknown_blocked=unknown_blocked,
            resolution=resolution,
            origin=origin,
            max_cells=max_cells,
        )

    @classmethod
    def from_json(
        cls,
        obj: Mapping[str, Any],
        *,
        resolution: float | None = None,
        origin: tuple[float, float, float] | None = None,
        max_cells: int = DEFAULT_MAX_CELLS,
    ) -> GridMap:
        """Build a map from a JSON-style mapping, dispatching on its keys.

        Parameters
        ----------
        obj : mapping
            One of ``{"rows": [...]}`` (see :meth:`from_rows`), ``{"width", "height",
            "obstacles": [[x, y], ...]}`` (see :meth:`from_cells`; what :meth:`to_dict`
            writes) or ``{"info", "data"}`` (see :meth:`from_occupancy_grid`). The first
            two may carry ``"resolution"`` (number or null) and ``"origin"`` ([x, y, yaw]).
        resolution : float, optional
            Overrides the object's resolution when given.
        origin : (float, float, float), optional
            Overrides the object's origin when given.
        max_cells : int
            Maximum ``width * height``.

        Returns
        -------
        GridMap

        Raises
        ------
        InvalidMapError
            ``field="map"`` (not a mapping, none of the known shapes, or the keys of two),
            and everything the dispatched constructor raises.
        MapTooLargeError
            ``field="cells"``.
        """
        if not isinstance(obj, Mapping):
            _bad(f"map must be a JSON object, got {type(obj).__name__}", "map", type(obj).__name__)
        kinds = [k for k in (("rows",), ("width", "height", "obstacles"), ("info", "data"))
                 if any(key in obj for key in k)]  # fmt: skip
        if len(kinds) > 1:  # which one was meant? Reading one would ignore the other.
            keys = sorted(str(k) for k in obj)
            _bad(f"map mixes the keys of {len(kinds)} kinds of map: {keys}", "map", keys)
        if "info" in obj and "data" in obj:
            return cls.from_occupancy_grid(
                obj, resolution=resolution, origin=origin, max_cells=max_cells
            )
        res = _check_resolution(resolution if resolution is not None else obj.get("resolution"))
        raw_origin = obj.get("origin")
        org = _check_origin(
            origin if origin is not None else (0.0, 0.0, 0.0) if raw_origin is None else raw_origin
        )
        if "rows" in obj:
            return cls.from_rows(obj["rows"], resolution=res, origin=org, max_cells=max_cells)
        if "width" in obj and "height" in obj:
            return cls.from_cells(
                obj["width"],
                obj["height"],
                obj.get("obstacles", []),
                resolution=res,
                origin=org,
                max_cells=max_cells,
            )
        keys = sorted(str(k) for k in obj)
        _bad(
            f"map needs 'rows', or 'width'/'height'/'obstacles', or 'info'/'data'; got keys {keys}",
            "map",
            keys,
        )

    @classmethod
    def load(
        cls,
        path: str | os.PathLike[str],
        *,
        resolution: float | None = None,
        origin: tuple[float, float, float] | None = None,
        max_cells: int = DEFAULT_MAX_CELLS,
    ) -> GridMap:
        """Load a map file, choosing the reader by its suffix.

        Parameters
        ----------
        path : str or os.PathLike
            ``.txt``: one row per line (see :meth:`from_rows`; trailing blank lines are
            ignored); ``.json``: :meth:`from_json`; ``.yaml``/``.yml``: :meth:`from_ros_yaml`.
        resolution : float, optional
            Metres per cell; overrides what the file says.
        origin : (float, float, float), optional
            Overrides what the file says (default (0, 0, 0) for ``.txt``).
        max_cells : int
            Maximum ``width * height``.

        Returns
        -------
        GridMap

        Raises
        ------
        OSError
            The file cannot be read: FileNotFoundError, IsADirectoryError,
            PermissionError, as :func:`open` raises them.
        InvalidMapError
            ``field="path"`` (unknown suffix, not UTF-8 text, invalid JSON, larger
            than a map of ``max_cells`` cells can be: 4 bytes a cell for ``.txt``, 16
            for ``.json``, plus 1 MiB), and everything the reader raises.
        """
        p = Path(path)
        if p.is_dir():  # whatever its name: not "an unknown file type"
            raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(p))
        suffix = p.suffix.lower()
        limit = _TEXT_BYTES_PER_CELL.get(suffix, 0) * max_cells + _SLACK_BYTES
        if suffix == ".txt":
            # Only a newline (LF, CRLF or an old Mac's CR) ends a row: str.splitlines() also
            # breaks at U+2028, \x1c, \x85 and the like, which made a 4-wide row two 2-wide
            # ones instead of an error.
            text = _read_text(p, limit)
            if any(sep in text for sep in _OTHER_LINE_BREAKS):
                lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
            else:  # the fast split, and the same one here
                lines = text.splitlines()
            while lines and not lines[-1].strip():
                lines.pop()
            return cls.from_rows(
                lines,
                resolution=resolution,
                origin=origin if origin is not None else (0.0, 0.0, 0.0),
                max_cells=max_cells,
            )
        if suffix == ".json":
            text = _read_text(p, limit)
            try:
                obj = json.loads(text)
            # JSONDecodeError is a ValueError, like an int too long to convert
            except (ValueError, RecursionError) as exc:
                _bad(f"{str(p)!r} is not valid JSON: {exc}", "path", str(p))
            return cls.from_json(obj, resolution=resolution, origin=origin, max_cells=max_cells)
        if suffix in (".yaml", ".yml"):
            return cls.from_ros_yaml(p, resolution=resolution, origin=origin, max_cells=max_cells)
        _bad(
            f"unknown map file type {suffix!r} for {str(p)!r} (use .txt, .json, .yaml or .yml)",
            "path",
            str(p),
        )

    # ------------------------------------------------------------------ properties

    @property
    def width(self) -> int:
        """Number of columns (x extent), cells."""
        return int(self._blocked.shape[1])

    @property
    def height(self) -> int:
        """Number of rows (y extent), cells."""
        return int(self._blocked.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)``, the shape of :attr:`blocked`."""
        return (self.height, self.width)

    @property
    def n_cells(self) -> int:
        """``width * height``."""
        return int(self._blocked.size)

    @property
    def n_blocked(self) -> int:
        """Number of blocked cells."""
        return int(np.count_nonzero(self._blocked))

    @property
    def resolution(self) -> float | None:
        """Metres per cell, or None for a map without scale."""
        return self._resolution

    @property
    def origin(self) -> Origin:
        """``(x, y, yaw)``: metres, metres, radians; the corner of cell (0, 0)."""
        return self._origin

    @property
    def blocked(self) -> NDArray[np.bool_]:
        """Read-only bool array, shape (height, width), indexed ``[y, x]``."""
        return self._blocked

    def _distance_to_blocked(
        self, xs: NDArray[np.int64], ys: NDArray[np.int64]
    ) -> NDArray[np.float64]:
        """Euclidean distance, cells, from each cell (xs, ys) to the nearest blocked cell
        (inf on a map with none). The nearest blocked cell of a free one always has a free
        neighbour, so a tree of those edge cells, built once per map, answers: a map's
        distance transform cost ~0.15 s on 1500² each time a restored network asked."""
        if self._edges is None:
            b = self._blocked
            if not b.any():
                return np.full(len(xs), np.inf)
            near_free = ndimage.binary_dilation(~b, structure=np.ones((3, 3), bool))
            ey, ex = np.nonzero(b & near_free)
            if ey.size == 0:  # every cell blocked: a free cell to ask about cannot exist
                ey, ex = np.nonzero(b)
            object.__setattr__(self, "_edges", cKDTree(np.column_stack([ex, ey])))
        assert self._edges is not None
        dist, _ = self._edges.query(np.column_stack([xs, ys]))
        out = np.asarray(dist, dtype=np.float64)
        out[self._blocked[ys, xs]] = 0.0  # inside a wall, as the distance transform says
        return out

    @property
    def digest(self) -> str:
        """SHA-256 hex digest of the size, cells, resolution and origin.

        Stable across processes and platforms: equal maps have equal digests.
        """
        if self._digest is None:
            h = hashlib.sha256(_DIGEST_TAG)
            h.update(struct.pack("<QQ", self.width, self.height))
            h.update(np.packbits(self._blocked, axis=None).tobytes())
            if self._resolution is None:
                h.update(b"\0")
            else:
                h.update(b"\1" + struct.pack("<d", self._resolution))
            h.update(struct.pack("<ddd", *self._origin))
            object.__setattr__(self, "_digest", h.hexdigest())
        assert self._digest is not None
        return self._digest

    # ------------------------------------------------------------------ queries

    def in_bounds(self, cell: tuple[int, int]) -> bool:
        """Whether ``cell`` = (x, y) lies inside the map.

        Raises
        ------
        InvalidParameterError
            ``field="cell"``: not a pair of integers.
        """
        x, y = _cell_of(cell, "cell")
        return 0 <= x < self.width and 0 <= y < self.height

    def _checked(self, cell: tuple[int, int]) -> Cell:
        c = _cell_of(cell, "cell")
        if not (0 <= c[0] < self.width and 0 <= c[1] < self.height):
            raise OutOfBoundsError(
                f"cell {shown(c)} is outside the {self.width}x{self.height} map",
                field="cell",
                value=c,
            )
        return c

    def is_blocked(self, cell: tuple[int, int]) -> bool:
        """Whether ``cell`` = (x, y) is blocked.

        Raises
        ------
        OutOfBoundsError
            ``field="cell"``: outside the map.
        InvalidParameterError
            ``field="cell"``: not a pair of integers.
        """
        x, y = self._checked(cell)
        return bool(self._blocked[y, x])

    def cell_to_world(self, cell: tuple[int, int]) -> tuple[float, float]:
        """World coordinates (metres) of the centre of ``cell``.

        ``origin + (cell + 0.5) * resolution`` per axis; the origin yaw is ignored (as in
        Nav2) and a map without resolution uses 1.0.

        Raises
        ------
        OutOfBoundsError
            ``field="cell"``: outside the map.
        InvalidParameterError
            ``field="cell"``: not a pair of integers.
        """
        x, y = self._checked(cell)
        r = 1.0 if self._resolution is None else self._resolution
        return (self._origin[0] + (x + 0.5) * r, self._origin[1] + (y + 0.5) * r)

    def world_to_cell(self, point: tuple[float, float]) -> Cell:
        """The cell containing the world point ``(wx, wy)`` (metres).

        ``floor((w - origin) / resolution)`` per axis; the origin yaw is ignored (as in
        Nav2) and a map without resolution uses 1.0.

        Raises
        ------
        OutOfBoundsError
            ``field="point"``: not a finite (x, y) pair, or outside the map.
        """
        if not _is_vector(point) or len(point) != 2 or not all(is_finite(v) for v in point):
            raise OutOfBoundsError(
                f"point must be a finite (x, y) pair in metres, got {shown(point)}",
                field="point",
                value=point,
            )
        r = 1.0 if self._resolution is None else self._resolution
        fx = (float(point[0]) - self._origin[0]) / r
        fy = (float(point[1]) - self._origin[1]) / r
        # Compared before math.floor, which raises on a quotient that overflowed to inf.
        if not (0 <= fx < self.width and 0 <= fy < self.height):
            if math.isfinite(fx) and math.isfinite(fy):
                cell = f"cell {shown((math.floor(fx), math.floor(fy)))}"
            else:
                cell = "more cells away than a float holds"
            raise OutOfBoundsError(
                f"point {shown(tuple(point))} ({cell}) is outside the "
                f"{self.width}x{self.height} map",
                field="point",
                value=point,
            )
        return (math.floor(fx), math.floor(fy))

    # ------------------------------------------------------------------ export

    def to_rows(self) -> list[str]:
        """The map as text rows (``#`` blocked, ``.`` free); element 0 is y = 0."""
        chars = np.where(self._blocked, ord("#"), ord(".")).astype(np.uint8)
        return [line.tobytes().decode("ascii") for line in chars]

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description that :meth:`from_json` reads back unchanged.

        Returns
        -------
        dict
            ``{"width", "height", "obstacles": [[x, y], ...] (row-major order),
            "resolution": float | None, "origin": [x, y, yaw]}``.
        """
        ys, xs = np.nonzero(self._blocked)
        return {
            "width": self.width,
            "height": self.height,
            "obstacles": np.stack([xs, ys], axis=1).tolist(),
            "resolution": self._resolution,
            "origin": list(self._origin),
        }

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, GridMap):
            return NotImplemented
        return (
            self._resolution == other._resolution
            and self._origin == other._origin
            and self._blocked.shape == other._blocked.shape
            and bool(np.array_equal(self._blocked, other._blocked))
        )

    def __hash__(self) -> int:
        return hash(self.digest)

    def __repr__(self) -> str:
        extra = "" if self._origin == (0.0, 0.0, 0.0) else f", origin={self._origin}"
        return (
            f"GridMap({self.width}x{self.height}, {self.n_blocked} blocked, "
            f"resolution={self._resolution}{extra})"
        )


def _rebuild(rows: list[str], resolution: float | None, origin: Origin) -> GridMap:
    return GridMap.from_rows(
        rows, resolution=resolution, origin=origin, max_cells=len(rows) * len(rows[0])
    )


# ---------------------------------------------------------------------------- parsing


def _bool_array(blocked: ArrayLike, max_cells: int) -> NDArray[np.bool_]:
    """Validate a bool-like 2-D array and return it as bool (GridMap copies it)."""
    try:
        arr = np.asarray(blocked)
    except (ValueError, TypeError) as exc:
        _bad(f"blocked must be a rectangular 2-D array ({exc})", "blocked", type(blocked).__name__)
    if arr.ndim != 2:
        _bad(f"blocked must be 2-D (height, width), got shape {arr.shape}", "blocked", arr.shape)
    h, w = arr.shape
    if h == 0:
        _bad(f"map has no rows: shape {arr.shape}", "height", h)
    if w == 0:
        _bad(f"map has no columns: shape {arr.shape}", "width", w)
    _check_size(w, h, max_cells)
    if arr.dtype == np.bool_:
        return arr
    if arr.dtype.kind not in "iuf":
        _bad(f"blocked must be bool-like, got dtype {arr.dtype}", "blocked", str(arr.dtype))
    ones = arr == 1
    bad = np.flatnonzero(~(ones | (arr == 0)))
    if bad.size:
        y, x = divmod(int(bad[0]), w)
        v = arr[y, x].item()
        _bad(
            f"blocked must hold only 0/1 or booleans; found {shown(v)} at [y={y}, x={x}]",
            "blocked",
            v,
        )
    return np.ascontiguousarray(ones)


def _parse_rows(rows: Sequence[str], max_cells: int) -> NDArray[np.bool_]:
    if isinstance(rows, str | bytes) or not isinstance(rows, Sequence):
        _bad(
            f"rows must be a list of strings, got {type(rows).__name__}",
            "rows",
            type(rows).__name__,
        )
    if len(rows) == 0:
        _bad(f"rows is empty (got {list(rows)!r}): a map needs at least one row", "rows", [])
    for i, row in enumerate(rows):
        if not isinstance(row, str):
            _bad(f"rows[{i}] must be a string, got {shown(row)}", f"rows[{i}]", row)
    width = len(rows[0])
    if width == 0:
        _bad("rows[0] is empty: a map needs at least one column", "rows[0]", rows[0])
    for i, row in enumerate(rows):
        if len(row) != width:
            # An unknown character first: a line separator left inside a row (U+2028, say)
            # makes that row look long and blames the next one.
            for y, earlier in enumerate(rows[: i + 1]):
                if (m := _UNKNOWN_CELL.search(earlier)) is not None:
                    _refuse_character(y, m.start(), m.group())
            _bad(
                f"rows[{i}] has length {len(row)}, expected {width} (the length of rows[0])",
                f"rows[{i}]",
                row,
            )
    _check_size(width, len(rows), max_cells)
    # One UTF-32 buffer for the whole map: a code point per cell, checked in bulk. A lone
    # surrogate (JSON can carry one) is passed through as its code point, an unknown one.
    raw = "".join(rows).encode("utf-32-le", "surrogatepass")
    codes = np.frombuffer(raw, dtype="<u4").reshape(len(rows), width)
    grid: NDArray[np.bool_] = codes == ord("#")
    bad = np.flatnonzero(~(grid | (codes == ord("."))))
    if bad.size:
        y, x = divmod(int(bad[0]), width)
        _refuse_character(y, x, rows[y][x])
    return grid


_UNKNOWN_CELL = re.compile(r"[^#.]")


def _refuse_character(y: int, x: int, ch: str) -> NoReturn:
    _bad(
        f"rows[{y}] has unknown character {ch!r} at column {x} (use '#' blocked, '.' free)",
        f"rows[{y}]",
        ch,
    )


def _parse_cells(
    cells: Iterable[tuple[int, int]], width: int, height: int, field: str
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Validate ``(x, y)`` cells inside a ``width`` x ``height`` map; return (xs, ys)."""
    if isinstance(cells, str | bytes | Mapping) or not isinstance(cells, Iterable):
        _bad(f"{field} must be a list of [x, y] cells, got {shown(cells)}", field, cells)
    items = list(cells)
    if not items:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty
    try:
        arr = np.asarray(items)
    except (ValueError, TypeError):
        arr = np.empty(0, dtype=object)
    # numpy turns True into 1 when it sits beside integers, so look for it in the input.
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.dtype.kind not in "iu" or _has_bool(items):
        # Slow path only to name the first malformed entry.
        for i, c in enumerate(items):
            if not _is_vector(c) or len(c) != 2 or not all(is_int(v) for v in c):
                _bad(
                    f"{field}[{i}] must be an [x, y] pair of integers, got {shown(c)}",
                    f"{field}[{i}]",
                    c,
                )
            if not (0 <= c[0] < width and 0 <= c[1] < height):  # before int64 can overflow
                _bad(
                    f"{field}[{i}] = {shown([int(c[0]), int(c[1])])} is outside the "
                    f"{width}x{height} map",
                    f"{field}[{i}]",
                    c,
                )
        arr = np.array([[int(c[0]), int(c[1])] for c in items], dtype=np.int64)
    xs, ys = arr[:, 0], arr[:, 1]
    outside = np.flatnonzero((xs < 0) | (xs >= width) | (ys < 0) | (ys >= height))
    if outside.size:
        i = int(outside[0])
        c = (int(xs[i]), int(ys[i]))
        _bad(
            f"{field}[{i}] = {list(c)} is outside the {width}x{height} map",
            f"{field}[{i}]",
            items[i],
        )
    return xs.astype(np.intp), ys.astype(np.intp)


def _occupancy_values(data: object, n: int) -> NDArray[np.int64]:
    """Validate OccupancyGrid ``data`` (n integers in -1..100) and return it as int64."""
    if data is None or isinstance(data, str | bytes | bytearray | Mapping):
        _bad(
            f"data must be a list of {n} integers, got {type(data).__name__}",
            "data",
            type(data).__name__,
        )
    try:
        arr = np.asarray(data)
    except (ValueError, TypeError):
        arr = np.empty(0, dtype=object)
        _bad("data must be a flat list of integers", "data", type(data).__name__)
    if arr.ndim != 1:
        _bad(f"data must be a flat list of integers, got shape {arr.shape}", "data", arr.shape)
    if arr.size != n:
        _bad(f"data has {arr.size} values, expected width*height = {n}", "data", arr.size)
    if arr.dtype.kind == "f":
        # Integral floats (e.g. from a JSON encoder that writes 0.0) are accepted.
        nonint = np.flatnonzero(~np.isfinite(arr) | (arr != np.round(arr)))
        if nonint.size:
            i = int(nonint[0])
            v = arr[i].item()
            _bad(f"data[{i}] must be an integer in -1..100, got {shown(v)}", f"data[{i}]", v)
    elif arr.dtype.kind not in "iu" or (not isinstance(data, np.ndarray) and _has_bool(data)):
        # Mixed or non-numeric input (True beside integers becomes 1 in numpy): name the
        # first element that is not an integer.
        for i, v in enumerate(data):  # type: ignore[arg-type]
            if not is_int(v):
                _bad(f"data[{i}] must be an integer in -1..100, got {shown(v)}", f"data[{i}]", v)
            if not -1 <= v <= 100:  # also those beyond int64, which numpy keeps as objects
                _bad(f"data[{i}] = {shown(v)} is outside -1..100", f"data[{i}]", v)
    # Checked before the cast, which would wrap a uint64 above 2**63 round to negative.
    bad = np.flatnonzero((arr < -1) | (arr > 100))
    if bad.size:
        i = int(bad[0])
        v = arr[i].item()
        _bad(f"data[{i}] = {v} is outside -1..100", f"data[{i}]", v)
    return arr.astype(np.int64)


def _ros_blocked(
    pixels: NDArray[np.uint8] | NDArray[np.uint16],
    maxval: int,
    has_alpha: bool,
    mode: str,
    negate: bool,
    occupied_thresh: float,
    free_thresh: float,
    unknown_blocked: bool,
) -> NDArray[np.bool_]:
    """map_server's pixel rules (module docstring), in image row order."""
    px = pixels.astype(np.float64)
    colour = px[:, :, :-1] if has_alpha else px
    if colour.shape[2] == 1:
        colour = np.repeat(colour, 3, axis=2)  # grey counts as R = G = B
    if mode == "trinary" and has_alpha:
        shade = np.concatenate([colour, px[:, :, -1:]], axis=2).mean(axis=2) / maxval
    else:
        shade = colour.mean(axis=2) / maxval

    if mode == "raw":
        value = np.floor(shade * 255.0 + 0.5)
        unknown = value > 100
        occupied = ~unknown & (value / 100.0 > occupied_thresh)
    else:
        occ = shade if negate else 1.0 - shade
        occupied = occ > occupied_thresh
        if mode == "trinary":
            unknown = ~occupied & ~(occ < free_thresh)
        else:  # scale: in-between shades are a cost we do not model, hence free
            unknown = (px[:, :, -1] < maxval) if has_alpha else np.zeros_like(occupied)
            occupied &= ~unknown
    result: NDArray[np.bool_] = occupied | (unknown & unknown_blocked)
    return result
