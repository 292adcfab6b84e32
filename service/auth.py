"""API keys, tenants and the per-key rate limit.

``PLANNER_API_KEYS="tenant-a:<sha256 hex>,tenant-b:<sha256 hex>"``: only hashes sit in the
configuration (``python -m service hash-key`` prints one). Clients send
``Authorization: Bearer <key>`` on HTTP and on the WebSocket handshake. Without keys the
service is open (one tenant, ``default``) and may only bind to a loopback address unless
that is explicitly allowed.

The rate limit is a token bucket per key: ``rate`` requests a second, bursts of ``burst``.
``MemoryLimiter`` counts in this process (with replicas each limits separately);
``RedisLimiter`` keeps the buckets in the shared Redis, so the limit holds across replicas.
"""

from __future__ import annotations

import argparse
import getpass
import hashlib
import hmac
import ipaddress
import math
import re
import secrets
import sys
import time
from typing import Any, Protocol

from starlette.requests import HTTPConnection

from . import logs
from .errors import ServiceError

__all__ = [
    "DEFAULT_TENANT",
    "Authenticator",
    "MemoryLimiter",
    "RateLimited",
    "RedisLimiter",
    "Unauthorized",
    "add_hash_key_arguments",
    "check_exposure",
    "hash_key",
    "parse_api_keys",
    "require_tenant",
    "run_hash_key",
]

DEFAULT_TENANT = "default"
_HEX64 = re.compile(r"^[0-9a-f]{64}$")
_TENANT = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


class Unauthorized(ServiceError):
    """401 with ``WWW-Authenticate: Bearer``."""

    status, code, title = 401, "Unauthorized", "Missing or invalid API key"
    headers = {"WWW-Authenticate": 'Bearer realm="planner"'}


class RateLimited(ServiceError):
    """429 with ``Retry-After`` (whole seconds, at least 1)."""

    status, code, title = 429, "RateLimited", "Too many requests"

    def __init__(self, retry_after_s: float) -> None:
        self.retry_after = max(1, math.ceil(retry_after_s))
        super().__init__(f"rate limit exceeded; retry in {self.retry_after} s")
        self.headers = {"Retry-After": str(self.retry_after)}


def hash_key(key: str) -> str:
    """The sha256 hex digest of an API key: what ``PLANNER_API_KEYS`` holds."""
    return hashlib.sha256(key.encode("utf-8")).hexdigest()


def parse_api_keys(spec: str) -> dict[str, str]:
    """``"tenant:hash,tenant:hash"`` -> {hash: tenant}; a tenant may hold several keys."""
    keys: dict[str, str] = {}
    for i, item in enumerate(p.strip() for p in spec.split(",")):
        if not item:
            continue
        tenant, sep, digest = item.rpartition(":")
        digest = digest.strip().lower()
        if not sep or not _TENANT.match(tenant.strip()):
            # The value is not quoted: a plain-text key put here by mistake stays out of logs.
            raise ValueError(f"api_keys[{i}]: expected 'tenant:<sha256 hex>' (value not shown)")
        if not _HEX64.match(digest):
            raise ValueError(
                f"api_keys[{i}] ({tenant.strip()}): the key must be given as its sha256 hex "
                "digest (python -m service hash-key), not in plain text"
            )
        if digest in keys:
            raise ValueError(f"api_keys[{i}]: the same key is listed twice")
        keys[digest] = tenant.strip()
    return keys


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def check_exposure(host: str, keys: dict[str, str], allow_open: bool) -> None:
    """Refuse to serve without keys beyond loopback unless allowed (the app warns when open)."""
    if not keys and not allow_open and not _is_loopback(host):
        raise ValueError(
            f"refusing to bind {host} without API keys: set PLANNER_API_KEYS "
            "(or PLANNER_ALLOW_OPEN=true to serve unauthenticated on purpose)"
        )


class AuthConfig(Protocol):
    """The part of ``Settings`` auth reads (``Settings`` imports this module)."""

    @property
    def api_keys(self) -> str: ...
    @property
    def rate_limit_per_s(self) -> float: ...
    @property
    def rate_limit_burst(self) -> int: ...


class Limiter(Protocol):
    async def hit(self, key: str) -> float:
        """Take one token for ``key``; 0 when allowed, else the seconds until one is free."""
        ...


class MemoryLimiter:
    """Token buckets in this process."""

    def __init__(self, rate: float, burst: int) -> None:
        self.rate, self.burst = rate, burst
        self._buckets: dict[str, tuple[float, float]] = {}

    async def hit(self, key: str) -> float:
        now = time.monotonic()
        tokens, ts = self._buckets.get(key, (float(self.burst), now))
        tokens = min(float(self.burst), tokens + (now - ts) * self.rate)
        if tokens >= 1:
            self._buckets[key] = (tokens - 1, now)
            return 0.0
        self._buckets[key] = (tokens, now)
        return (1 - tokens) / self.rate


_BUCKET = """
local t = redis.call('TIME')
local now = tonumber(t[1]) + tonumber(t[2]) / 1000000
local rate, burst = tonumber(ARGV[1]), tonumber(ARGV[2])
local s = redis.call('HMGET', KEYS[1], 'tokens', 'ts')
local tokens = tonumber(s[1]) or burst
local ts = tonumber(s[2]) or now
tokens = math.min(burst, tokens + math.max(0, now - ts) * rate)
local wait = 0
if tokens >= 1 then tokens = tokens - 1 else wait = (1 - tokens) / rate end
redis.call('HSET', KEYS[1], 'tokens', tostring(tokens), 'ts', tostring(now))
redis.call('PEXPIRE', KEYS[1], math.ceil(burst / rate * 1000) + 1000)
return tostring(wait)
"""


class RedisLimiter:
    """Token buckets in Redis (``{prefix}rl:{key}``): one limit across every replica.

    ``client`` is a ``redis.asyncio.Redis``; an unreachable Redis raises the store's
    ``StoreUnavailableError`` (503), as every other store call does.
    """

    def __init__(self, client: Any, rate: float, burst: int, prefix: str = "planner:") -> None:
        self.rate, self.burst, self.prefix = rate, burst, prefix
        self._script = client.register_script(_BUCKET)

    async def hit(self, key: str) -> float:
        from redis.exceptions import ConnectionError as RedisConnectionError
        from redis.exceptions import TimeoutError as RedisTimeoutError

        from .redis_store import StoreUnavailableError

        try:
            wait = await self._script(
                keys=[self.prefix + "rl:" + key], args=[self.rate, self.burst]
            )
        except (RedisConnectionError, RedisTimeoutError, OSError) as exc:
            raise StoreUnavailableError("rate limiter unreachable") from exc
        return float(wait)


class Authenticator:
    """Bearer key -> tenant, then one token from the key's bucket."""

    def __init__(self, keys: dict[str, str], limiter: Limiter | None = None) -> None:
        self.keys = keys
        self.limiter = limiter

    @classmethod
    def from_settings(cls, settings: AuthConfig, redis_client: Any = None) -> Authenticator:
        """From ``Settings``; with a ``redis_client`` the limit is shared by the replicas."""
        keys = parse_api_keys(settings.api_keys)
        limiter: Limiter | None = None
        if settings.rate_limit_per_s > 0:
            if redis_client is not None:
                limiter = RedisLimiter(
                    redis_client, settings.rate_limit_per_s, settings.rate_limit_burst
                )
            else:
                limiter = MemoryLimiter(settings.rate_limit_per_s, settings.rate_limit_burst)
        return cls(keys, limiter)

    @property
    def open(self) -> bool:
        return not self.keys

    def identify(self, authorization: str | None) -> tuple[str, str]:
        """(tenant, key id) of an ``Authorization`` header; raise Unauthorized."""
        if self.open:
            return DEFAULT_TENANT, "open"
        scheme, _, token = (authorization or "").strip().partition(" ")
        if scheme.lower() != "bearer" or not token.strip():
            raise Unauthorized("send the API key as 'Authorization: Bearer <key>'")
        presented = hash_key(token.strip()).encode()
        found: str | None = None
        for digest in self.keys:  # compare with every key: the time does not depend on which
            if hmac.compare_digest(presented, digest.encode()):
                found = digest
        if found is None:
            raise Unauthorized("the API key is not valid")
        return self.keys[found], found[:16]

    async def tenant(self, conn: HTTPConnection) -> str:
        tenant, key_id = self.identify(conn.headers.get("authorization"))
        if self.limiter is not None:
            wait = await self.limiter.hit(key_id)
            if wait > 0:
                raise RateLimited(wait)
        return tenant


async def require_tenant(conn: HTTPConnection) -> str:
    """The ``TenantDep`` dependency: the caller's tenant (HTTP or WebSocket handshake).

    A refused WebSocket handshake gets the same problem+json answer as HTTP (401 with
    ``WWW-Authenticate``, 429 with ``Retry-After``), sent as the handshake's response by
    the error handler (ASGI's WebSocket denial response); it used to be a close (1008)
    that clients saw as a bare 403."""
    auth: Authenticator | None = getattr(conn.app.state, "auth", None)
    tenant = DEFAULT_TENANT if auth is None else await auth.tenant(conn)
    logs.bind(tenant=tenant)  # on every log line of the request from here on
    return tenant


# -- python -m service hash-key --------------------------------------------------------


def add_hash_key_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("key", nargs="?", help="the API key (default: read from stdin / prompt)")
    p.add_argument("--tenant", help="print a ready PLANNER_API_KEYS entry 'tenant:hash'")
    p.add_argument(
        "--generate", action="store_true", help="make a new random key; print it and its hash"
    )


def run_hash_key(args: argparse.Namespace) -> int:
    if args.generate:
        key = secrets.token_urlsafe(32)
        print(f"key: {key}", file=sys.stderr)  # noqa: T201
    elif args.key is not None:
        key = args.key
    elif sys.stdin.isatty():
        key = getpass.getpass("API key: ")
    else:
        key = sys.stdin.readline().rstrip("\r\n")
    if not key:
        print("no key given", file=sys.stderr)  # noqa: T201
        return 2
    digest = hash_key(key)
    print(f"{args.tenant}:{digest}" if args.tenant else digest)  # noqa: T201
    return 0
