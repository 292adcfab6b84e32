"""Request and response bodies of the v1 API (HTTP and WebSocket)."""

from __future__ import annotations

import contextlib
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    FailFast,
    Field,
    Tag,
    ValidationError,
    ValidatorFunctionWrapHandler,
    WithJsonSchema,
    WrapValidator,
    model_validator,
)
from pydantic_core import InitErrorDetails, PydanticCustomError

__all__ = [
    "Activity",
    "Cell",
    "CellsMap",
    "ClientMessage",
    "GoalUpdate",
    "Health",
    "MapIn",
    "MapOut",
    "MapRef",
    "ObstacleUpdate",
    "ObstacleUpdateOut",
    "ObstacleUpsert",
    "OccupancyGridMap",
    "ParamsIn",
    "ParamsOut",
    "PathOut",
    "Pose",
    "Problem",
    "ProblemItem",
    "RosMap",
    "RowsMap",
    "SessionCreate",
    "SessionOut",
    "StatusName",
    "StepOut",
    "StepRequest",
]


def _whole(value: Any) -> Any:
    """A float with no fractional part as the integer it is: JSON Schema's integer takes
    3.0, and so does planner_core; strict validation would not."""
    # Past 2**63 a float stays one, so its error quotes 1e+308, not an int of 1024 bits.
    if type(value) is float and value.is_integer() and abs(value) < 2**63:
        return int(value)
    return value


def _whole_items(value: Any, handler: ValidatorFunctionWrapHandler) -> Any:
    """``_whole`` for every item of a long list, paid only by a list that needs it: a
    per-item validator would slow every OccupancyGrid upload by two thirds."""
    try:
        return handler(value)
    except ValidationError:
        if not isinstance(value, list) or not any(type(v) is float for v in value):
            raise
        fast = _whole_by_numpy(value)
        if fast is not None:
            # A list that fails is checked again item by item, for its error to quote
            # what was sent.
            with contextlib.suppress(ValidationError):
                return handler(fast)
        return handler([_whole(v) for v in value])


def _whole_by_numpy(value: list[Any]) -> list[int] | None:
    """``value``, all ints and whole floats below 2**63, as ints, converted by numpy (4M
    floats in 0.5 s, ``_whole`` item by item in 1.3 s); None for any other list. An int
    past 2**53 numpy rounds, but no such int passes the range check after."""
    if not set(map(type, value)) <= {int, float}:
        return None
    try:
        arr = np.asarray(value, dtype=np.float64)
    except OverflowError:  # an int past 2**1024
        return None
    if not np.all((np.trunc(arr) == arr) & (np.abs(arr) < 2**63)):  # nan, inf, fractions
        return None
    whole: list[int] = arr.astype(np.int64).tolist()
    return whole


Whole = BeforeValidator(_whole)
Count = Annotated[int, Field(ge=0, le=2**31 - 1), Whole]
Coord = Annotated[int, Field(ge=-(2**31), le=2**31 - 1), Whole]
Cell = Annotated[list[Coord], Field(min_length=2, max_length=2, description="[x, y] cell")]
StatusName = Literal["moving", "waiting", "arrived", "deadlock", "unreachable"]
ObstacleId = Annotated[str, Field(min_length=1, max_length=128)]
# A length bound also makes pydantic refuse a lone surrogate, which no store key can hold.
MapId = Annotated[str, Field(min_length=1, max_length=128)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
# Lists a body can make long stop at their first bad item: each error costs far more than
# the item (a list of a million bad cells took 15 minutes to refuse, at 4 GB).
Many = FailFast()
_MAX_UNKNOWN = 20  # unknown keys of one object reported; the rest are dropped unreported
# The bounds planner_core's Params checks, stated in the spec too.
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Magnitude = Annotated[float, Field(gt=0, le=1e100, allow_inf_nan=False)]  # A, B, D, E
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)

    @model_validator(mode="before")
    @classmethod
    def _few_unknown_fields(cls, data: Any) -> Any:
        # pydantic reports each unknown key, and FastAPI copies every report twice: a
        # body of a million keys held the event loop ~7 s. Past a few, the rest are
        # dropped unreported, and the known fields are checked as ever.
        if isinstance(data, dict) and len(data) > len(cls.model_fields) + _MAX_UNKNOWN:
            known, kept = cls.model_fields, 0
            trimmed = {}
            for key, value in data.items():
                if key in known or kept < _MAX_UNKNOWN:
                    trimmed[key] = value
                    kept += key not in known
            return trimmed
        return data


# --- maps -----------------------------------------------------------------------------------


class _MapCommon(_In):
    resolution: Annotated[float, Field(gt=0, le=1e6, description="metres/cell")] | None = None
    origin: Annotated[list[Finite], Field(min_length=2, max_length=3)] | None = Field(
        default=None, description="[x, y] or [x, y, yaw] of cell (0, 0)'s corner, metres / radians"
    )


class RowsMap(_MapCommon):
    """Text rows: ``#`` blocked, ``.`` free; row 0 is y = 0."""

    # An empty row is InvalidMap (ragged, or an empty map): the spec says so, the check
    # stays planner_core's, which names the row.
    rows: Annotated[
        list[Annotated[str, WithJsonSchema({"type": "string", "minLength": 1})]],
        Field(min_length=1),
        Many,
    ]


class CellsMap(_MapCommon):
    """Size plus the list of blocked cells."""

    width: Annotated[int, Field(ge=1, le=2**31 - 1), Whole]
    height: Annotated[int, Field(ge=1, le=2**31 - 1), Whole]
    obstacles: Annotated[list[Cell], Many] = Field(default_factory=list)


class OccupancyGridMap(_MapCommon):
    """A nav_msgs/OccupancyGrid-shaped map: ``info`` (width, height, resolution, origin), data."""

    info: dict[str, Any]
    # -1 unknown, else occupancy %
    data: Annotated[list[Annotated[int, Field(ge=-1, le=100)]], Many, WrapValidator(_whole_items)]
    unknown_blocked: bool = True
    occupied_threshold: Annotated[int, Field(ge=0, le=100), Whole] = 65


class RosMap(_MapCommon):
    """A map_server map: the YAML fields plus the PGM/PNG image, base64-encoded."""

    image_data: Annotated[str, Field(min_length=1, description="base64 PGM (P2/P5) or PNG")]
    image: str | None = Field(
        default=None, description="the YAML's image file name (informational)"
    )
    negate: Annotated[int, Field(ge=0, le=1), Whole] = 0
    occupied_thresh: Annotated[float, Field(ge=0, le=1)] = 0.65
    free_thresh: Annotated[float, Field(ge=0, le=1)] = 0.196
    mode: Literal["trinary", "scale", "raw"] = "trinary"
    unknown_blocked: bool = True


def _map_kind(v: Any) -> str | None:
    """Which map variant a body is, by the key only that variant has: its errors are then
    the ones reported (tried as a plain union, every variant's errors came back, and the
    first named a field the client never meant to send)."""
    if isinstance(v, BaseModel):
        return type(v).__name__
    if not isinstance(v, dict):
        return None
    for key, kind in (
        ("rows", "RowsMap"),
        ("image_data", "RosMap"),
        ("info", "OccupancyGridMap"),
        ("data", "OccupancyGridMap"),
        ("width", "CellsMap"),
        ("height", "CellsMap"),
    ):
        if key in v:
            return kind
    return None


# The tags of MapIn's kinds, which pydantic puts in an error's location (service.errors
# takes them out: they are not fields a client sent).
MAP_KINDS = frozenset({"RowsMap", "CellsMap", "OccupancyGridMap", "RosMap"})

MapIn = Annotated[
    Annotated[RowsMap, Tag("RowsMap")]
    | Annotated[CellsMap, Tag("CellsMap")]
    | Annotated[OccupancyGridMap, Tag("OccupancyGridMap")]
    | Annotated[RosMap, Tag("RosMap")],
    Discriminator(
        _map_kind,
        custom_error_type="map_kind",
        custom_error_message=(
            "a map needs rows, width and height, info and data (an OccupancyGrid), or "
            "image_data (a ROS map_server image)"
        ),
    ),
]


class Pose(BaseModel):
    x: float
    y: float


class MapOut(BaseModel):
    id: str
    width: int
    height: int
    resolution: float | None
    origin: list[float]
    n_cells: int
    blocked_cells: int
    digest: str
    sessions: int = Field(description="sessions currently using the map")


class MapRef(BaseModel):
    id: str
    width: int
    height: int


# --- sessions -------------------------------------------------------------------------------


class ParamsIn(_In):
    """Model parameters; unset ones take the library's defaults (the paper's values)."""

    model: Literal["discrete", "shunting"] | None = None
    gamma: Positive | None = None
    E: Magnitude | None = None
    beta: Positive | None = None
    radius: Annotated[float, Field(ge=1, le=3)] | None = None
    A: Magnitude | None = None
    B: Magnitude | None = None
    D: Magnitude | None = None
    mu: Positive | None = None
    dt: Positive | None = None
    safety_margin: Annotated[int, Field(ge=0, le=64), Whole] | None = None
    safety_mode: Literal["hard", "soft"] | None = None
    robot_radius: Annotated[float, Field(ge=0, le=1e6)] | None = None
    inflation_radius: Annotated[float, Field(ge=0, le=1e6)] | None = None
    corner_cutting: bool | None = Field(
        default=None,
        description="allow a diagonal step between two blocked orthogonal cells (the "
        "paper's literal weights); by default a diagonal needs one of them free",
    )
    move_rule: Literal["activity", "weighted"] | None = Field(
        default=None,
        description="next cell: the neighbour with the highest activity (eq. (5), the "
        "default) or with the highest w_ij x_j, which gives shorter paths but more turns in "
        "open areas unless turn_tolerance is raised (0.25-0.5)",
    )
    turn_tolerance: NonNegative | None = None
    soft_attenuation: Annotated[float, Field(ge=0, le=1e6)] | None = None
    tolerance: Positive | None = None
    max_iterations: Annotated[int, Field(ge=1, le=2**31 - 1), Whole] | None = None
    iterations_per_step: Count | Literal["converge"] = Field(
        default="converge",
        description="model iterations before each move (the paper's real-time mode) or 'converge'",
    )

    def core_dict(self) -> dict[str, Any]:
        """The fields planner_core's Params takes (unset ones left to its defaults)."""
        return self.model_dump(exclude_none=True, exclude={"iterations_per_step"})


class ParamsOut(BaseModel):
    model_config = ConfigDict(extra="allow")

    model: str
    iterations_per_step: int | Literal["converge"]


class SessionCreate(_In):
    # What _one_map checks, for the spec's readers: exactly one of the two that is not
    # null (a null counts as absent; a body with "map": null alone is refused).
    model_config = ConfigDict(
        json_schema_extra={
            "oneOf": [
                {"required": [key], "properties": {key: {"not": {"type": "null"}}}}
                for key in ("map", "map_id")
            ]
        }
    )

    map: MapIn | None = Field(default=None, description="an inline map (stored for this session)")
    map_id: MapId | None = Field(default=None, description="a map uploaded with POST /v1/maps")
    start: Cell
    goal: Cell
    params: ParamsIn = ParamsIn()

    @model_validator(mode="after")
    def _one_map(self) -> SessionCreate:
        if (self.map is None) == (self.map_id is None):
            # Located at the field, with its value: the model's own error would quote the
            # whole body back.
            given = self.map_id is not None
            msg = "give exactly one of 'map' and 'map_id'" + (", not both" if given else "")
            error = InitErrorDetails(
                type=PydanticCustomError("value_error", msg),  # the type it had
                loc=("map_id",) if given else ("map",),
                input=self.map_id,
            )
            raise ValidationError.from_exception_data(type(self).__name__, [error])
        return self


class SessionOut(BaseModel):
    id: str
    position: Cell
    goal: Cell
    status: StatusName
    iteration: int
    version: int
    converged: bool
    obstacles: int = Field(description="moving obstacles currently set")
    params: ParamsOut
    map: MapRef
    pose: Pose | None = Field(
        default=None, description="position in metres (maps with a resolution)"
    )
    goal_pose: Pose | None = None
    expires_at: float = Field(description="unix time the idle session will be freed at")


class ObstacleUpsert(_In):
    id: ObstacleId
    cells: Annotated[list[Cell], Many]
    ttl_s: Annotated[float, Field(gt=0, le=1e9)] | None = None


class ObstacleUpdate(_In):
    upsert: Annotated[list[ObstacleUpsert], Many] = Field(default_factory=list)
    remove: Annotated[list[ObstacleId], Many] = Field(default_factory=list)
    clear: bool = Field(default=False, description="remove every moving obstacle first")


class ObstacleUpdateOut(BaseModel):
    version: int
    obstacles: int


class GoalUpdate(_In):
    goal: Cell


class StepRequest(_In):
    moves: Annotated[int, Field(ge=1, le=2**31 - 1), Whole] = Field(
        default=1,
        description="vehicle moves, up to arrival or unreachable; past "
        "PLANNER_MAX_MOVES_PER_REQUEST (10,000) 413 TooBig",
    )
    iterations: Count | None = Field(
        default=None,
        description="model iterations before each move; null = the session's setting; moves x "
        "iterations past PLANNER_MAX_ITERATIONS_PER_REQUEST (1,000,000) 413 TooBig",
    )


class StepOut(BaseModel):
    command: Cell = Field(description="next command location L_n")
    position: Cell
    status: StatusName
    iteration: int
    version: int
    converged: bool = Field(
        description="false while the landscape is not stationary: the time or iteration "
        "budget ran out, or (iterations_per_step) a step's few iterations left it moving"
    )
    commands: list[Cell] | None = Field(default=None, description="every command, when moves > 1")
    pose: Pose | None = None


class PathOut(BaseModel):
    status: StatusName
    path: list[Cell]
    length: float = Field(description="cells, octile")
    length_m: float | None = None
    turns: int
    min_clearance: float | None
    mean_clearance: float | None = None
    iterations: int
    converged: bool
    reason: str | None = None


class Activity(BaseModel):
    encoding: Literal["log"]
    width: int
    height: int
    iteration: int
    data: list[list[float | None]] = Field(description="rows y = 0..height-1; null = -inf")


class Health(BaseModel):
    status: Literal["ok"]


class ProblemItem(BaseModel):
    loc: list[str | int]
    msg: str
    type: str | None = None
    input: str | None = Field(
        default=None, description="the rejected value, as Python's repr shortened to ~60 characters"
    )


class Problem(BaseModel):
    """RFC 9457 problem details plus a stable machine ``code``."""

    type: str
    title: str
    status: int
    detail: str
    code: str
    errors: list[ProblemItem] | None = None


# --- WebSocket ------------------------------------------------------------------------------


# Bounded like the ids above, so a lone surrogate (which JSON can spell) is refused too: the
# reply that echoes it could not be encoded.
MessageId = Annotated[str, Field(max_length=128)]
# Within 64 bits, signed or not: a longer one came back in full, 4000 digits of it.
MessageNumber = Annotated[int, Field(ge=-(2**63), le=2**64 - 1)]


class _Msg(_In):
    id: MessageId | MessageNumber | None = Field(default=None, description="echoed in the reply")


# The versions an If-Match header can name (18 digits): a longer one is no version here
# either, rather than a conflict quoting a 300-digit number back.
Version = Annotated[int, Field(ge=0, le=10**18 - 1), Whole]


class WsObstacles(_Msg, ObstacleUpdate):
    type: Literal["obstacles"]
    version: Version | None = Field(default=None, description="like If-Match")


class WsGoal(_Msg, GoalUpdate):
    type: Literal["goal"]
    version: Version | None = None


class WsStep(_Msg, StepRequest):
    type: Literal["step"]
    version: Version | None = None


class WsPath(_Msg):
    type: Literal["path"]


class WsState(_Msg):
    type: Literal["state"]


class WsSubscribe(_Msg):
    type: Literal["subscribe"]
    # At most one step every 1000 s: a smaller rate is a ticker that never fires.
    hz: Annotated[float, Field(ge=1e-3)] = 10.0


class WsUnsubscribe(_Msg):
    type: Literal["unsubscribe"]


ClientMessage = Annotated[
    WsObstacles | WsGoal | WsStep | WsPath | WsState | WsSubscribe | WsUnsubscribe,
    Field(discriminator="type"),
]
