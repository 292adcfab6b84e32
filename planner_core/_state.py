"""Exact binary form of a network's state.

Layout: ``b"TMPN"``, a little-endian ``uint16`` format version, then a zlib stream of a
``uint32`` header length, a JSON header (parameters, goal, vehicle, heading, iteration,
moving obstacles with their expiry times, map metadata and array sizes) and the raw
arrays: log-activity (float64), visited flags and, optionally, the static map (bit-packed),
and the cells still pending convergence (int64). Derived arrays (cell kinds, margin band,
soft penalties) are recomputed on load from the same inputs, so they need no storage.
"""

from __future__ import annotations

import json
import struct
import zlib
from typing import Any

import numpy as np

from .errors import StateFormatError

MAGIC = b"TMPN"
VERSION = 1


def pack(header: dict[str, Any], arrays: dict[str, np.ndarray]) -> bytes:
    """Serialise a JSON-able header and named arrays."""
    header = dict(header)
    header["arrays"] = [[name, a.dtype.str, list(a.shape)] for name, a in arrays.items()]
    head = json.dumps(header, separators=(",", ":"), allow_nan=True).encode()
    body = b"".join(np.ascontiguousarray(a).tobytes() for a in arrays.values())
    payload = struct.pack("<I", len(head)) + head + body
    return MAGIC + struct.pack("<H", VERSION) + zlib.compress(payload, 1)


def unpack(data: bytes) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Inverse of :func:`pack`; raises StateFormatError on anything it cannot read."""
    if not isinstance(data, (bytes, bytearray, memoryview)) or bytes(data[:4]) != MAGIC:
        raise StateFormatError("not a network state (bad magic)", field="state", value=None)
    if len(data) < 6:
        raise StateFormatError(
            "network state truncated before its version", field="state", value=None
        )
    (version,) = struct.unpack("<H", bytes(data[4:6]))
    if version != VERSION:
        raise StateFormatError(
            f"state format version {version} is not supported", field="version", value=version
        )
    try:
        stream = zlib.decompressobj()
        payload = stream.decompress(bytes(data[6:]))
        # zlib stops at the end of its stream: anything after it is not ours.
        if not stream.eof or stream.unused_data:
            raise ValueError("truncated or trailing bytes around the compressed stream")
        (n,) = struct.unpack("<I", payload[:4])
        header = json.loads(payload[4 : 4 + n])
        offset = 4 + n
        arrays = {}
        for name, dtype, shape in header.pop("arrays"):
            dt = np.dtype(dtype)
            count = int(np.prod(shape)) if shape else 1
            size = count * dt.itemsize
            if offset + size > len(payload):
                raise ValueError(f"array {name} is truncated")
            arrays[name] = np.frombuffer(payload, dt, count, offset).reshape(shape).copy()
            offset += size
        if offset != len(payload):
            raise ValueError("trailing bytes after the arrays")
    except (zlib.error, struct.error, ValueError, KeyError, TypeError) as exc:
        raise StateFormatError(f"corrupt network state: {exc}", field="state", value=None) from None
    return header, arrays
