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
from typing import Any

import numpy as np

from ._values import int_pair, is_finite, is_int, is_number
from .errors import InvalidParameterError, OutOfBoundsError, PlannerError, shown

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
        self.size = 0  # the cells of all obstacles together, an empty one counted as one

    def __getitem__(self, oid: str) -> DynamicObstacle:
        return self._items[oid]

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def view(self) -> Mapping[str, DynamicObstacle]:
        """A read-only, live view of the obstacles by id, without the methods that change
        them (handed out as ``Network.obstacles``)."""
        return ObstacleView(self._items)

    def _cells(self, cells: Iterable[object]) -> dict[Cell, int]:
        """The cells, each with the index it was first given at (duplicates dropped)."""
        # A list or a tuple first: the abstract-class checks cost more than the cells do
        # for the one-cell obstacles of a restored state with many.
        if type(cells) not in (list, tuple) and (
            isinstance(cells, str | bytes | Mapping) or not isinstance(cells, Iterable)
        ):
            raise InvalidParameterError(
                f"cells={shown(cells)} must be a list of (x, y) cells", field="cells", value=cells
            )
        out: dict[Cell, int] = {}
        for i, c in enumerate(cells):
            pair: Cell | None
            if type(c) is tuple and len(c) == 2 and type(c[0]) is int and type(c[1]) is int:
                pair = (c[0], c[1])  # the common case, without int_pair's checks
            else:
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
            out.setdefault((x, y), i)
        return out

    def update(
        self,
        upsert: Iterable[tuple[object, Iterable[object], object]] = (),
        remove: Iterable[object] = (),
        *,
        clear: bool = False,
        now: float = 0.0,
        batch: bool = True,
        max_size: int | None = None,
        absolute: bool = False,
    ) -> tuple[list[Cell], list[str]]:
        """Clear, then remove ids, then upsert ``(id, cells, ttl)``: all of it or, when an
        input is refused, none of it.

        Returns the cells whose blocked state changed and the removed ids that named no
        obstacle. ``batch``: errors name the input as ``upsert[i].cells[j]`` or
        ``remove[i]`` (else as ``cells[j]``, ``ttl``, ``id``, for one obstacle).
        ``max_size``: the most cells all obstacles may cover together (:attr:`size`).
        ``absolute``: each upsert's third item is its expiry time, checked by the caller
        (restoring a state), not a time-to-live.
        """
        if max_size is not None and not (is_int(max_size) and max_size >= 0):
            raise InvalidParameterError(
                f"max_cells={shown(max_size)} must be an integer >= 0",
                field="max_cells",
                value=max_size,
            )
        final: dict[str, DynamicObstacle | None] = dict.fromkeys(self._items) if clear else {}
        missing: list[str] = []
        for i, oid in enumerate(_items(remove, "remove")):
            try:
                name = _check_id(oid)
            except PlannerError as exc:
                if batch:
                    exc.field = f"remove[{i}]"
                raise
            if (final[name] if name in final else self._items.get(name)) is None:
                missing.append(name)
            final[name] = None
        given: list[tuple[str, dict[Cell, int]]] = []
        for i, item in enumerate(_items(upsert, "upsert")):
            if not (isinstance(item, tuple | list) and len(item) == 3):
                raise InvalidParameterError(
                    f"upsert[{i}]={shown(item)} must be an (id, cells, ttl) triple",
                    field=f"upsert[{i}]",
                    value=item,
                )
            oid, cells, ttl = item
            try:
                name = _check_id(oid)
                new = self._cells(cells)
                expires = (None if ttl is None else float(ttl)) if absolute else _expiry(ttl, now)
            except PlannerError as exc:
                if batch:  # named as a field of the item (a context manager cost 10%)
                    exc.field = f"upsert[{i}].{exc.field}" if exc.field else f"upsert[{i}]"
                raise
            given.append((name, new))
            final.pop(name, None)  # set again last, as an upsert always has been
            final[name] = DynamicObstacle(tuple(new), expires)
        # The coverage after the batch, counted where it changes, and refused past the
        # counter's range before anything changed.
        delta: dict[Cell, int] = {}
        size = self.size
        replaced = []  # the obstacles the batch takes off their cells
        for oid, ob in final.items():
            old = self._items.get(oid)
            if old is ob:
                continue
            size += _size(ob) - _size(old)
            if old is not None:
                replaced.append(old)
                for c in old.cells:
                    delta[c] = delta.get(c, 0) - 1
            for c in ob.cells if ob is not None else ():
                delta[c] = delta.get(c, 0) + 1
        # Only a batch that adds cells is refused: one that removes some must get a set
        # over a lowered limit back under it.
        if max_size is not None and size > max_size and size > self.size:
            raise InvalidParameterError(
                f"the moving obstacles would cover {size} cells, over the limit of {max_size}",
                field="upsert",
                value=size,
            )
        top = int(np.iinfo(self.count.dtype).max)
        for (x, y), d in delta.items():
            if d > 0 and int(self.count[y, x]) + d > top:
                # Name the upsert that takes the cell past the limit (of an id upserted
                # twice, only the last counts).
                n = int(self.count[y, x]) - sum((x, y) in old.cells for old in replaced)
                last = {name: i for i, (name, _) in enumerate(given)}
                for i, (name, cs) in enumerate(given):
                    n += last[name] == i and (x, y) in cs
                    if n > top:
                        field = f"cells[{cs[(x, y)]}]"
                        raise InvalidParameterError(
                            f"cell ({x}, {y}) would be covered by more than {top} obstacles",
                            field=f"upsert[{i}].{field}" if batch else field,
                            value=[x, y],
                        )
        flipped = []
        for (x, y), d in delta.items():
            before = int(self.count[y, x])
            self.count[y, x] = before + d
            if (before == 0) != (before + d == 0):
                flipped.append((x, y))
        for oid, ob in final.items():
            self._items.pop(oid, None)
            if ob is not None:
                self._items[oid] = ob
        self.size = size
        return flipped, missing

    def upsert(
        self, oid: str, cells: Iterable[object], ttl: float | None, now: float
    ) -> list[Cell]:
        """Set obstacle ``oid`` to cover ``cells``; returns cells whose blocked state changed."""
        return self.update([(oid, cells, ttl)], now=now, batch=False)[0]

    def remove(self, oid: str) -> list[Cell] | None:
        """Remove ``oid``; returns the restored cells, or None if there was no such obstacle."""
        flipped, missing = self.update(remove=[oid], batch=False)
        return None if missing else flipped

    def clear(self) -> list[Cell]:
        """Remove every obstacle; returns the restored cells."""
        ys, xs = np.nonzero(self.count)
        self._items.clear()
        self.count[:] = 0
        self.size = 0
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


def _items(values: object, field: str) -> Iterable[Any]:
    """A batch's list of items: any iterable but a string (whose characters are no ids)."""
    if isinstance(values, str | bytes | Mapping) or not isinstance(values, Iterable):
        raise InvalidParameterError(
            f"{field}={shown(values)} must be a list", field=field, value=values
        )
    return values


def _size(ob: DynamicObstacle | None) -> int:
    return 0 if ob is None else max(1, len(ob.cells))


def _expiry(ttl: object, now: float) -> float | None:
    """The absolute expiry of a time-to-live given at ``now`` (None: never expires)."""
    if ttl is None:
        return None
    if not (is_number(ttl) and ttl > 0):  # a bool is no time
        raise InvalidParameterError(
            f"ttl={shown(ttl)} must be a number of seconds > 0", field="ttl", value=ttl
        )
    if is_finite(ttl):
        return now + float(ttl)
    return math.inf  # inf, or an int too large for a float: never expires


def _check_id(oid: object) -> str:
    if not isinstance(oid, str) or not oid:
        raise InvalidParameterError(
            f"obstacle id {shown(oid)} must be a non-empty string", field="id", value=oid
        )
    return oid


class ObstacleView(Mapping[str, DynamicObstacle]):
    """A read-only, live mapping of obstacle ids to obstacles. Copied or pickled, it gives a
    plain dict: a snapshot."""

    __slots__ = ("_items",)

    def __init__(self, items: Mapping[str, DynamicObstacle]) -> None:
        self._items = items

    def __getitem__(self, oid: str) -> DynamicObstacle:
        return self._items[oid]

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __repr__(self) -> str:
        return f"ObstacleView({dict(self._items)!r})"

    def __reduce__(
        self,
    ) -> tuple[type[dict[str, DynamicObstacle]], tuple[dict[str, DynamicObstacle]]]:
        return (dict, (dict(self._items),))
