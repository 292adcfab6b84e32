"""Encodings of the activity landscape: JSON rows, ``.npy`` bytes and a PNG heat map."""

from __future__ import annotations

import io
import struct
import zlib
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["heatmap_png", "log_rows", "npy_bytes"]

# A perceptual ramp (dark blue -> teal -> yellow), interpolated over the finite log-activity.
_RAMP = np.array(
    [[13, 8, 135], [84, 2, 163], [139, 10, 165], [185, 50, 137], [219, 92, 104],
     [244, 136, 73], [254, 188, 43], [240, 249, 33]],
    dtype=np.float64,
)
_ZERO = (0, 0, 0)          # activity exactly 0 (-inf in log units)
_STATIC = (40, 40, 40)     # map obstacles
_DYNAMIC = (220, 30, 30)   # moving obstacles
_VIRTUAL = (150, 150, 150) # safety margin
_VEHICLE = (30, 144, 255)
_GOAL = (0, 200, 70)


def log_rows(a: npt.NDArray[np.float64]) -> list[list[float | None]]:
    """Rows y = 0..h-1 with ``None`` for -inf."""
    out: list[list[float | None]] = np.where(np.isfinite(a), a, np.nan).tolist()
    return [[None if v != v else v for v in row] for row in out]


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
    rgb = np.zeros((h, w, 3), dtype=np.uint8)
    finite = np.isfinite(log_activity)
    if finite.any():
        lo, hi = float(log_activity[finite].min()), float(log_activity[finite].max())
        t = np.zeros_like(log_activity)
        t[finite] = (log_activity[finite] - lo) / (hi - lo) if hi > lo else 1.0
        pos = t * (len(_RAMP) - 1)
        i0 = np.clip(np.floor(pos).astype(np.int64), 0, len(_RAMP) - 2)
        frac = (pos - i0)[..., None]
        colour = _RAMP[i0] * (1 - frac) + _RAMP[i0 + 1] * frac
        rgb[finite] = colour[finite].astype(np.uint8)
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
        + chunk(b"IDAT", zlib.compress(raw.tobytes(), 6))
        + chunk(b"IEND", b"")
    )
