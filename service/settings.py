"""Service configuration: one typed object read from the environment (``PLANNER_`` prefix)."""

from __future__ import annotations

from typing import Annotated, Literal
from urllib.parse import urlsplit

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from .auth import parse_api_keys

__all__ = ["Settings"]

_SCHEMES = ("memory://", "redis://", "rediss://")


class Settings(BaseSettings):
    """Limits and wiring; every value is validated at start-up."""

    # Not inf or nan: PLANNER_SESSION_TTL_S=inf passed, and every create then failed (500).
    model_config = SettingsConfigDict(
        env_prefix="PLANNER_", extra="ignore", frozen=True, allow_inf_nan=False
    )

    host: str = "127.0.0.1"
    port: Annotated[int, Field(ge=0, le=65535)] = 8000
    store_url: str = "memory://"
    # Each Redis call's limit. At 1 s (before session 23) the 40 MB record of a 2000²
    # session, read while two others converged, timed out against a healthy Redis.
    store_timeout_s: Annotated[float, Field(gt=0, le=60)] = 5.0

    max_cells: Annotated[int, Field(ge=1, le=50_000_000)] = 4_000_000
    max_maps: Annotated[int, Field(ge=1)] = 1000
    max_sessions: Annotated[int, Field(ge=1)] = 1000
    max_session_cells: Annotated[int, Field(ge=1)] = 64_000_000  # the memory store's sessions
    session_ttl_s: Annotated[float, Field(gt=0, le=365 * 86400)] = 3600.0
    max_body_bytes: Annotated[int, Field(ge=1024, le=1 << 30)] = 16 << 20
    # Longest wait for the next part of a body (nginx's client_body_timeout is the same idea).
    body_timeout_s: Annotated[float, Field(gt=0, le=3600)] = 60.0
    max_iterations_per_request: Annotated[int, Field(ge=1)] = 1_000_000
    max_moves_per_request: Annotated[int, Field(ge=1)] = 10_000
    max_obstacle_cells: Annotated[int, Field(ge=1)] = 10_000  # one session's moving obstacles
    request_time_budget_s: Annotated[float, Field(gt=0, le=600)] = 10.0
    max_stream_hz: Annotated[float, Field(gt=0, le=1000)] = 100.0

    api_keys: str = ""  # "tenant:<sha256 hex>,..." (python -m service hash-key)
    allow_open: bool = False  # serve without keys on a non-loopback address
    rate_limit_per_s: Annotated[float, Field(ge=0)] = 0.0  # per key; 0: no limit
    rate_limit_burst: Annotated[int, Field(ge=1)] = 20
    log_format: Literal["json", "text"] = "json"
    warm_up: bool = True  # compile / load the planner's kernels at start-up, not on a request
    # How long a SIGTERM waits for requests and streams in progress; a client trickling a
    # body kept a replica alive past compose's stop_grace_period before it had a limit.
    shutdown_timeout_s: Annotated[int, Field(ge=1, le=3600)] = 20

    @field_validator("store_url")
    @classmethod
    def _known_store(cls, value: str) -> str:
        # The messages quote no more of the URL than its scheme: it may hold a password.
        if not value.startswith(_SCHEMES):
            got = repr(value.partition("://")[0]) if "://" in value else "no scheme"
            raise ValueError(f"store_url: supported schemes are {', '.join(_SCHEMES)}, got {got}")
        if value.startswith("memory://"):
            return value  # what follows is ignored, as it always was
        from redis.connection import parse_url

        # Checked here, not when the store first connects: a port of "abc" got through and
        # start-up died with a traceback. The messages name no password.
        try:
            parse_url(value)  # type: ignore[no-untyped-call]
        except ValueError as exc:
            raise ValueError(f"store_url: {exc}") from None
        db = urlsplit(value).path.strip("/")
        if db and not db.isdigit():
            raise ValueError(f"store_url: the database must be a number, got {db!r}")
        return value

    @field_validator("api_keys")
    @classmethod
    def _valid_keys(cls, value: str) -> str:
        parse_api_keys(value)  # a malformed or plain-text key fails at start-up
        return value

    @property
    def sweep_interval_s(self) -> float:
        """How often idle sessions are looked for: often enough to free them near their TTL."""
        return max(0.05, min(10.0, self.session_ttl_s / 4))
