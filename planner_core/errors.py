"""Exceptions raised by planner_core.

Every error names the offending field and value, so a caller (the CLI, the HTTP
service) can report it without parsing the message. Each class carries a stable
``code`` that the service reuses as its machine-readable error code.

Hierarchy::

    PlannerError
    ├── InvalidMapError          malformed map input (ragged rows, bad characters,
    │   └── MapTooLargeError     thresholds out of order, ...) / more cells than allowed
    ├── InvalidParameterError    a model or planner parameter out of range
    ├── OutOfBoundsError         a cell outside the map
    │   ├── StartOutsideMapError
    │   └── GoalOutsideMapError
    ├── OccupiedError            a cell that must be free is blocked
    │   ├── StartOccupiedError
    │   └── GoalOccupiedError
    ├── NoPathError              the goal cannot be reached from the start
    └── StateFormatError         a serialised network state that cannot be read
        └── StaleStateError      a well-formed state whose parameters are no longer accepted
"""

from __future__ import annotations

import reprlib

__all__ = [
    "GoalOccupiedError",
    "GoalOutsideMapError",
    "InvalidMapError",
    "InvalidParameterError",
    "MapTooLargeError",
    "NoPathError",
    "OccupiedError",
    "OutOfBoundsError",
    "PlannerError",
    "StaleStateError",
    "StartOccupiedError",
    "StartOutsideMapError",
    "StateFormatError",
]


class _Echo(reprlib.Repr):
    # reprlib, because a message that quotes a whole map is no use; and an int too long
    # for str() (over 4300 digits) would raise ValueError in the middle of reporting.
    def repr_int(self, x: int, level: int) -> str:
        if x.bit_length() > 4 * self.maxlong:
            return f"<int of {x.bit_length()} bits>"
        return super().repr_int(x, level)


_echo = _Echo()  # keyword arguments only from Python 3.12
_echo.maxlevel, _echo.maxdict, _echo.maxlist, _echo.maxtuple = 3, 4, 6, 6
_echo.maxstring, _echo.maxlong, _echo.maxother = 60, 40, 60


def shown(value: object) -> str:
    """The offending value as an error message quotes it: its repr, bounded in length.

    Any value can be shown: containers are cut after a few items, strings and ints after
    a few dozen characters, and an int too long to print is given by its size in bits.

    >>> shown("x" * 100)
    "'xxxxxxxxxxxxxxxxxxxxxxxxxxx...xxxxxxxxxxxxxxxxxxxxxxxxxxxx'"
    >>> shown((10**5000, 3))
    '(<int of 16610 bits>, 3)'
    """
    return _echo.repr(value)


class PlannerError(Exception):
    """Base class of every planner_core error.

    Parameters
    ----------
    message : str
        Human-readable description, naming the field and the value.
    field : str, optional
        Dotted name of the offending input, e.g. ``"rows[3]"`` or ``"goal"``.
    value : object, optional
        The offending value as given (kept for error reports).
    """

    code = "PlannerError"

    def __init__(self, message: str, *, field: str | None = None, value: object = None) -> None:
        super().__init__(message)
        self.message = message
        self.field = field
        self.value = value


class InvalidMapError(PlannerError, ValueError):
    """A map description that cannot be turned into a grid."""

    code = "InvalidMap"


class MapTooLargeError(InvalidMapError):
    """A map with more cells than the configured limit."""

    code = "TooBig"


class InvalidParameterError(PlannerError, ValueError):
    """A model or planner parameter outside its valid range."""

    code = "ValidationError"


class OutOfBoundsError(PlannerError, ValueError):
    """A cell outside the map."""

    code = "OutOfBounds"


class StartOutsideMapError(OutOfBoundsError):
    code = "StartOutsideMap"


class GoalOutsideMapError(OutOfBoundsError):
    code = "GoalOutsideMap"


class OccupiedError(PlannerError, ValueError):
    """A cell that has to be free is blocked."""

    code = "Occupied"


class StartOccupiedError(OccupiedError):
    code = "StartOccupied"


class GoalOccupiedError(OccupiedError):
    code = "GoalOccupied"


class NoPathError(PlannerError):
    """The goal cannot be reached from the start."""

    code = "NoValidPath"


class StateFormatError(PlannerError, ValueError):
    """Serialised network state that is truncated, corrupt or of an unknown version."""

    code = "InvalidState"


class StaleStateError(StateFormatError):
    """A state written by an earlier version whose parameters this one rejects (e.g. a
    shunting network whose excitation sustains itself): start a new network."""

    code = "StaleState"
