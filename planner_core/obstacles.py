"""Named moving obstacles with optional time-to-live.

An obstacle is an id and the cells it covers now. Upserting replaces its cells; cells it
leaves are restored to the static map (several obstacles may overlap, so coverage is
counted per cell). An obstacle given ``ttl`` seconds disappears when it has not been
refreshed for that long. Times are wall-clock seconds (``time.time()``) so that a state
stored by one service replica expires correctly on another.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass

import numpy as np

from ._values import int_pair, is_finite, is_number
from .errors import InvalidParameterError, OutOfBoundsError, shown

__all__ = ["DynamicObstacle", "ObstacleSet"]

Cell = tuple[int, int]


@dataclass(frozen=True)
class DynamicObstacle:
    """A moving obstacle: the cells it covers and when it expires (None: never)."""

    cells: tuple[Cell, ...]
    expires_at: float | None = None


class ObstacleSet(Mapping[str, DynamicObstacle]):
    """The moving obstacles of one network, with per-cell coverage counts.

    Parameters
    ----------
    width, height : int
        Map size in cells.
    """

    def __init__(self, width: int, height: int) -> None:
        self._w = width
        self._h = height
        self._items: dict[str, DynamicObstacle] = {}
        self.count = np.zeros((height, width), dtype=np.uint16)

    def __getitem__(self, oid: str) -> DynamicObstacle:
        return self._items[oid]

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def _cells(self, cells: Iterable[object]) -> tuple[Cell, ...]:
        if isinstance(cells, str | bytes | Mapping) or not isinstance(cells, Iterable):
            raise InvalidParameterError(
                f"cells={shown(cells)} must be a list of (x, y) cells", field="cells", value=cells
            )
        out: list[Cell] = []
        for i, c in enumerate(cells):
            pair = int_pair(c)
            if pair is None:
                raise OutOfBoundsError(
                    f"cells[{i}]={shown(c)} is not an (x, y) pair of integers",
                    field=f"cells[{i}]",
                    value=c,
                )
            x, y = pair
            if not (0 <= x < self._w and 0 <= y < self._h):
                raise OutOfBoundsError(
                    f"cells[{i}]={shown((x, y))} is outside the {self._w}x{self._h} map",
                    field=f"cells[{i}]",
                    value=[x, y],
                )
            out.append((x, y))
        return tuple(dict.fromkeys(out))

    def _cover(self, cells: tuple[Cell, ...], delta: int) -> list[Cell]:
        """Add ``delta`` to the coverage of ``cells``; return those whose blocked state flips."""
        flipped = []
        for x, y in cells:
            before = int(self.count[y, x])
            if delta < 0 and before == 0:
                continue
            if delta > 0 and before == np.iinfo(np.uint16).max:
                raise InvalidParameterError(
                    f"cell ({x}, {y}) is covered by too many obstacles", field="cells", value=[x, y]
                )
            self.count[y, x] = before + delta
            if (before == 0) != (self.count[y, x] == 0):
                flipped.append((x, y))
        return flipped

    def upsert(
        self, oid: str, cells: Iterable[object], ttl: float | None, now: float
    ) -> list[Cell]:
        """Set obstacle ``oid`` to cover ``cells``; returns cells whose blocked state changed."""
        if ttl is not None and not (is_number(ttl) and ttl > 0):  # a bool is no time
            raise InvalidParameterError(
                f"ttl={shown(ttl)} must be a number of seconds > 0", field="ttl", value=ttl
            )
        if ttl is None:
            expires = None
        elif is_finite(ttl):
            expires = now + float(ttl)
        else:  # inf, or an int too large for a float: never expires
            expires = math.inf
        return self.put(oid, cells, expires)

    def put(self, oid: str, cells: Iterable[object], expires_at: float | None) -> list[Cell]:
        """Set ``oid`` with an absolute expiry time (used when restoring a state)."""
        _check_id(oid)
        new = self._cells(cells)
        flipped: dict[Cell, None] = {}
        old = self._items.pop(oid, None)
        if old is not None:
            flipped.update(dict.fromkeys(self._cover(old.cells, -1)))
        for c in self._cover(new, +1):
            # A cell left and re-entered in the same update did not change.
            if c in flipped:
                del flipped[c]
            else:
                flipped[c] = None
        self._items[oid] = DynamicObstacle(new, expires_at)
        return list(flipped)

    def remove(self, oid: str) -> list[Cell] | None:
        """Remove ``oid``; returns the restored cells, or None if there was no such obstacle."""
        _check_id(oid)
        old = self._items.pop(oid, None)
        if old is None:
            return None
        return self._cover(old.cells, -1)

    def clear(self) -> list[Cell]:
        """Remove every obstacle; returns the restored cells."""
        ys, xs = np.nonzero(self.count)
        self._items.clear()
        self.count[:] = 0
        return list(zip(xs.tolist(), ys.tolist(), strict=True))

    def expire(self, now: float) -> tuple[list[str], list[Cell]]:
        """Drop obstacles whose time-to-live has run out by ``now``."""
        gone = [
            k for k, o in self._items.items() if o.expires_at is not None and o.expires_at <= now
        ]
        restored: list[Cell] = []
        for oid in gone:
            restored.extend(self.remove(oid) or ())
        return gone, restored


def _check_id(oid: object) -> None:
    if not isinstance(oid, str) or not oid:
        raise InvalidParameterError(
            f"obstacle id {shown(oid)} must be a non-empty string", field="id", value=oid
        )
