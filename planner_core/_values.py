"""Type checks for the numbers callers pass in, shared by every module that validates them."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, TypeAlias, TypeGuard, cast

import numpy as np

Number: TypeAlias = int | float | np.integer[Any] | np.floating[Any]


def is_int(value: object) -> TypeGuard[int | np.integer[Any]]:
    """An integer, numpy's included, but not a bool (which Python counts as one)."""
    return isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)


def is_number(value: object) -> TypeGuard[Number]:
    """A real number, numpy's included, but not a bool."""
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_
    )


def is_finite(value: object) -> TypeGuard[Number]:
    """A number that is finite as a float: not NaN or infinite, nor an int beyond 1.8e308,
    on which ``float()`` and ``math.isfinite`` raise OverflowError."""
    if not is_number(value):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def int_pair(value: object) -> tuple[int, int] | None:
    """``value`` as an (x, y) pair of integers (integral floats count, bools, numpy's
    included, do not), or None when it is not one. A set or a mapping is none: its order
    is not x, y."""
    if isinstance(value, set | frozenset | Mapping):
        return None
    try:
        cx, cy = cast(tuple[Any, Any], value)
        if isinstance(cx, bool | np.bool_) or isinstance(cy, bool | np.bool_):
            return None
        if int(cx) != cx or int(cy) != cy:
            return None
        return int(cx), int(cy)
    except (TypeError, ValueError, OverflowError):  # not a pair, not numbers, int(inf)
        return None
