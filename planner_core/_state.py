"""Exact binary form of a network's state.

Layout: ``b"TMPN"``, a little-endian ``uint16`` format version, a ``uint32`` CRC-32 of
the rest, then a ``uint32`` header length, a JSON header (parameters, goal, vehicle,
heading, iteration, the cell the landscape was built from, moving obstacles with their
expiry times, map metadata and array sizes) and the raw arrays: log-activity (float64),
visited flags and, optionally, the static map (bit-packed), and the cells still pending
convergence (int64).

The arrays are not compressed: float64 activity gains little (~20%) and zlib cost ten
times a Redis round trip on a 1024^2 map. Derived arrays (cell kinds, margin band, soft
penalties) are recomputed on load from the same inputs, so they need no storage.
"""

from __future__ import annotations

import json
import struct
import zlib
from typing import Any

import numpy as np

from .errors import StateFormatError

MAGIC = b"TMPN"
VERSION = 2
_PREFIX = struct.Struct("<4sHI")  # magic, version, crc32 of what follows


def join(header: dict[str, Any], body: bytes) -> bytes:
    """Frame a header (with its ``arrays`` list) and the concatenated array bytes."""
    head = json.dumps(header, separators=(",", ":"), allow_nan=True).encode()
    payload = struct.pack("<I", len(head)) + head + body
    return _PREFIX.pack(MAGIC, VERSION, zlib.crc32(payload)) + payload


def split(data: bytes) -> tuple[dict[str, Any], bytes]:
    """Inverse of :func:`join`: the header and the array bytes, checked for integrity."""
    if not isinstance(data, (bytes, bytearray, memoryview)) or bytes(data[:4]) != MAGIC:
        raise StateFormatError("not a network state (bad magic)", field="state", value=None)
    if len(data) < _PREFIX.size + 4:
        raise StateFormatError("network state truncated", field="state", value=len(data))
    _, version, crc = _PREFIX.unpack_from(bytes(data[: _PREFIX.size]))
    if version != VERSION:
        raise StateFormatError(
            f"state format version {version} is not supported", field="version", value=version
        )
    payload = bytes(data[_PREFIX.size :])
    if zlib.crc32(payload) != crc:
        raise StateFormatError("network state is corrupt (checksum)", field="state", value=None)
    (n,) = struct.unpack_from("<I", payload)
    try:
        header = json.loads(payload[4 : 4 + n])
    except ValueError as exc:
        raise StateFormatError(f"corrupt network state: {exc}", field="state", value=None) from None
    if not isinstance(header, dict):
        raise StateFormatError("corrupt network state: header", field="state", value=None)
    return header, payload[4 + n :]


def pack(header: dict[str, Any], arrays: dict[str, np.ndarray]) -> bytes:
    """Serialise a JSON-able header and named arrays."""
    header = dict(header)
    header["arrays"] = [[name, a.dtype.str, list(a.shape)] for name, a in arrays.items()]
    return join(header, b"".join(np.ascontiguousarray(a).tobytes() for a in arrays.values()))


def unpack(data: bytes) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Inverse of :func:`pack`; raises StateFormatError on anything it cannot read."""
    header, body = split(data)
    try:
        offset = 0
        arrays = {}
        for name, dtype, shape in header.pop("arrays"):
            dt = np.dtype(dtype)
            count = int(np.prod(shape)) if shape else 1
            size = count * dt.itemsize
            if offset + size > len(body):
                raise ValueError(f"array {name} is truncated")
            arrays[name] = np.frombuffer(body, dt, count, offset).reshape(shape).copy()
            offset += size
        if offset != len(body):
            raise ValueError("trailing bytes after the arrays")
    except (ValueError, KeyError, TypeError, OverflowError) as exc:  # OverflowError: inf shape
        raise StateFormatError(f"corrupt network state: {exc}", field="state", value=None) from None
    return header, arrays
