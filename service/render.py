"""Encodings of the activity landscape: JSON rows, ``.npy`` bytes and a PNG heat map."""

from __future__ import annotations

import io
import struct
import zlib
from typing import Any

import numpy as np
import numpy.typing as npt
from pydantic import TypeAdapter

__all__ = ["activity_json_chunk", "heatmap_png", "json_rows_per_chunk", "npy_bytes"]

# A perceptual ramp (dark blue -> teal -> yellow), interpolated over the finite log-activity.
_RAMP = np.array(
    [
        [13, 8, 135],
        [84, 2, 163],
        [139, 10, 165],
        [185, 50, 137],
        [219, 92, 104],
        [244, 136, 73],
        [254, 188, 43],
        [240, 249, 33],
    ],
    dtype=np.float64,
)
# The ramp sampled at 256 levels: the colours heatmap_png looks up.
_LUT = np.stack(
    [
        np.interp(np.linspace(0, len(_RAMP) - 1, 256), np.arange(len(_RAMP)), _RAMP[:, k])
        for k in range(3)
    ],
    axis=1,
).astype(np.uint8)
_ZERO = (0, 0, 0)  # activity exactly 0 (-inf in log units)
_STATIC = (40, 40, 40)  # map obstacles
_DYNAMIC = (220, 30, 30)  # moving obstacles
_VIRTUAL = (150, 150, 150)  # safety margin
_VEHICLE = (30, 144, 255)
_GOAL = (0, 200, 70)


_ROW: TypeAdapter[list[float | None]] = TypeAdapter(list[float | None])


def json_rows_per_chunk(width: int) -> int:
    """Rows per streamed piece of the JSON body: about 1 MB (~20 bytes per value)."""
    return max(1, (1 << 20) // (20 * max(1, width)))


def activity_json_chunk(
    log_activity: npt.NDArray[np.float64], iteration: int, y0: int, y1: int
) -> bytes:
    """Rows ``y0:y1`` of the ``Activity`` JSON body, with the header before row 0 and the
    closing after the last row: the pieces for ``0:k, k:2k, ...`` join to the whole body,
    byte for byte as pydantic dumps the model.

    Built a row at a time, so a worker thread never holds the GIL for more than one row
    (the event loop keeps serving).
    """
    h, w = log_activity.shape
    block = log_activity[y0:y1]
    finite = np.isfinite(block)
    # Per-row flags up front: a numpy reduction per row drops and retakes the GIL each time,
    # and a thread doing that thousands of times starves the event loop waiting for it.
    whole: list[bool] = np.all(finite, axis=1).tolist()
    rows: list[bytes] = []
    for k in range(y1 - y0):
        row: list[float | None] = block[k].tolist()
        if not whole[k]:
            row = [v if ok else None for v, ok in zip(row, finite[k].tolist(), strict=True)]
        rows.append(_ROW.dump_json(row))
    head = (
        b'{"encoding":"log","width":%d,"height":%d,"iteration":%d,"data":[' % (w, h, iteration)
        if y0 == 0
        else b","
    )
    return head + b",".join(rows) + (b"]}" if y1 == h else b"")


def npy_bytes(a: npt.NDArray[Any]) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=False)
    return buf.getvalue()


def heatmap_png(
    log_activity: npt.NDArray[np.float64],
    *,
    blocked: npt.NDArray[np.bool_],
    dynamic: npt.NDArray[np.bool_],
    virtual: npt.NDArray[np.bool_],
    position: tuple[int, int],
    goal: tuple[int, int],
    max_side: int = 1024,
) -> bytes:
    """An RGB PNG, row y = 0 at the top, each cell a square of up to 16 pixels."""
    h, w = log_activity.shape
    # Quantise to 256 levels and look the colours up: one take() instead of a per-cell blend.
    finite = np.isfinite(log_activity)
    level = np.full((h, w), 255, dtype=np.uint8)
    if finite.any():
        lo, hi = float(log_activity[finite].min()), float(log_activity[finite].max())
        if hi > lo:
            t = np.where(finite, log_activity, lo)
            t -= lo
            t *= 255.0 / (hi - lo)
            level = t.astype(np.uint8)
    rgb = _LUT.take(level, axis=0)
    rgb[~finite] = _ZERO
    rgb[virtual & ~blocked] = _VIRTUAL
    rgb[blocked] = _STATIC
    rgb[dynamic] = _DYNAMIC
    rgb[goal[1], goal[0]] = _GOAL
    rgb[position[1], position[0]] = _VEHICLE
    scale = max(1, min(16, max_side // max(h, w)))
    if scale > 1:
        rgb = np.repeat(np.repeat(rgb, scale, axis=0), scale, axis=1)
    return _png(rgb)


def _png(rgb: npt.NDArray[np.uint8]) -> bytes:
    h, w, _ = rgb.shape
    raw = np.concatenate([np.zeros((h, 1), dtype=np.uint8), rgb.reshape(h, w * 3)], axis=1)

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(kind + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)

    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(raw.tobytes(), 1))  # level 6: 5x the time, ~same size
        + chunk(b"IEND", b"")
    )
