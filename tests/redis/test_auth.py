"""API keys, tenants and the rate limiters (the Redis one on a fixture's redis-server)."""

from __future__ import annotations

import argparse
import asyncio
import hashlib
import io
from typing import Any

import pytest

from service.auth import (
    Authenticator,
    MemoryLimiter,
    RedisLimiter,
    Unauthorized,
    add_hash_key_arguments,
    check_exposure,
    hash_key,
    parse_api_keys,
    run_hash_key,
)

H1, H2 = hash_key("k1"), hash_key("k2")


def test_hash_key_is_sha256_hex() -> None:
    assert hash_key("secret") == hashlib.sha256(b"secret").hexdigest()


def test_parse_api_keys() -> None:
    assert parse_api_keys(f" tenant-a:{H1} , tenant-b:{H2.upper()},") == {
        H1: "tenant-a",
        H2: "tenant-b",
    }
    assert parse_api_keys("") == {}
    for bad in ("tenant-a:k1", f"{H1}", f":{H1}", f"a b:{H1}", f"a:{H1},b:{H1}"):
        with pytest.raises(ValueError):
            parse_api_keys(bad)


def test_identify() -> None:
    auth = Authenticator(parse_api_keys(f"a:{H1},b:{H2}"))
    assert auth.identify("Bearer k1")[0] == "a" and auth.identify("bearer  k2")[0] == "b"
    for header in (None, "", "Bearer", "Bearer k3", "Basic k1", f"Bearer {H1}"):
        with pytest.raises(Unauthorized):
            auth.identify(header)
    assert Authenticator({}).identify(None) == ("default", "open")


def test_exposure() -> None:
    check_exposure("0.0.0.0", {H1: "a"}, False)
    for host in ("127.0.0.1", "::1", "[::1]", "localhost", "127.0.0.2"):
        check_exposure(host, {}, False)
    with pytest.raises(ValueError, match="refusing to bind"):
        check_exposure("0.0.0.0", {}, False)
    check_exposure("0.0.0.0", {}, True)


def test_hash_key_command(capsys: pytest.CaptureFixture[str], monkeypatch: Any) -> None:
    p = argparse.ArgumentParser()
    add_hash_key_arguments(p)
    assert run_hash_key(p.parse_args(["k1"])) == 0
    assert capsys.readouterr().out.strip() == H1
    monkeypatch.setattr("sys.stdin", io.StringIO("k2\n"))
    assert run_hash_key(p.parse_args(["--tenant", "b"])) == 0
    assert capsys.readouterr().out.strip() == f"b:{H2}"
    assert run_hash_key(p.parse_args(["--generate"])) == 0
    out = capsys.readouterr()
    key = out.err.split("key: ")[1].strip()
    assert len(key) >= 40 and out.out.strip() == hash_key(key)


def test_memory_limiter() -> None:
    lim = MemoryLimiter(rate=1.0, burst=2)
    waits = [asyncio.run(lim.hit("k")) for _ in range(3)]
    assert waits[:2] == [0.0, 0.0] and 0 < waits[2] <= 1.0
    assert asyncio.run(lim.hit("other")) == 0.0


@pytest.mark.redis
def test_redis_limiter_is_shared(redis_server: Any) -> None:
    import redis.asyncio as aioredis

    async def body() -> list[float]:
        clients = [aioredis.Redis(port=redis_server.port) for _ in range(2)]
        try:
            lims = [RedisLimiter(c, rate=0.5, burst=3) for c in clients]
            return [await lims[i % 2].hit("key") for i in range(4)]
        finally:
            for c in clients:
                await c.aclose()

    waits = asyncio.run(body())
    assert waits[:3] == [0.0, 0.0, 0.0] and 1.0 < waits[3] <= 2.0
