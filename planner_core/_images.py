"""Minimal image codecs for map files: PGM (P2/P5) and PNG, in numpy and zlib only.

The decoders return the samples exactly as stored, top image row first (row 0 of the
returned array is the *top* of the picture); flipping a ROS map so that y = 0 is the
bottom is the caller's job (see :mod:`planner_core.grid`).

Supported input:

- PGM ``P2`` (plain) and ``P5`` (raw), ``maxval`` 1..65535 (two big-endian bytes per
  sample above 255).
- PNG of every standard colour type and bit depth (greyscale 1/2/4/8/16, grey+alpha 8/16,
  RGB 8/16, RGBA 8/16, palette 1/2/4/8 with optional ``tRNS``), plain or Adam7-interlaced,
  with all five scanline filters. Palette images are expanded to RGB (RGBA with ``tRNS``); a
  greyscale or RGB ``tRNS`` colour key becomes an alpha channel.

Every malformed or unsupported input raises :class:`~planner_core.errors.InvalidMapError`
with ``field="image"``; an image with more pixels than ``max_pixels`` raises
:class:`~planner_core.errors.MapTooLargeError` (``field="cells"``) before any pixel data
is decompressed.

The encoders write 8-bit greyscale and RGB PNGs (the service's heat maps).
"""

from __future__ import annotations

import re
import struct
import zlib
from dataclasses import dataclass, replace
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner_core.errors import InvalidMapError, InvalidParameterError, MapTooLargeError

__all__ = [
    "DecodedImage",
    "decode_image",
    "decode_pgm",
    "decode_png",
    "encode_png_gray8",
    "encode_png_rgb8",
]

PNG_SIGNATURE: Final = b"\x89PNG\r\n\x1a\n"

# colour type -> (channel names, allowed bit depths)
_PNG_COLOUR_TYPES: Final[dict[int, tuple[str, tuple[int, ...]]]] = {
    0: ("L", (1, 2, 4, 8, 16)),
    2: ("RGB", (8, 16)),
    3: ("P", (1, 2, 4, 8)),
    4: ("LA", (8, 16)),
    6: ("RGBA", (8, 16)),
}
_KNOWN_CRITICAL: Final = frozenset({b"IHDR", b"PLTE", b"IDAT", b"IEND"})


@dataclass(frozen=True, eq=False)
class DecodedImage:
    """Decoded image samples.

    Attributes
    ----------
    pixels : ndarray of uint8 or uint16, shape (height, width, channels)
        Samples as stored, top image row first. ``uint16`` for 16-bit PNGs and PGMs with
        ``maxval > 255``, ``uint8`` otherwise (sub-byte greyscale keeps its small values).
    mode : str
        ``"L"``, ``"LA"``, ``"RGB"`` or ``"RGBA"``: the meaning of the channels.
    maxval : int
        Value of a full-intensity sample (255, 65535, ``2**bit_depth - 1`` or PGM maxval);
        alpha uses the same scale (``maxval`` = opaque).
    """

    pixels: NDArray[np.uint8] | NDArray[np.uint16]
    mode: str
    maxval: int

    @property
    def width(self) -> int:
        """Width in pixels."""
        return int(self.pixels.shape[1])

    @property
    def height(self) -> int:
        """Height in pixels."""
        return int(self.pixels.shape[0])

    @property
    def has_alpha(self) -> bool:
        """Whether the last channel is alpha."""
        return self.mode in ("LA", "RGBA")


def _fail(reason: str, value: object = None) -> InvalidMapError:
    return InvalidMapError(f"image: {reason}", field="image", value=value)


# Decimal digits that always fit an int64; a header value or sample with more is out of
# range as it stands (and int() refuses more than 4300).
_MAX_DIGITS = 18


def _check_size(width: int, height: int, max_pixels: int | None) -> None:
    if max_pixels is not None and width * height > max_pixels:
        n = width * height
        raise MapTooLargeError(
            f"image of {width}x{height} = {n} cells is more than the limit of {max_pixels} cells",
            field="cells",
            value=n,
        )


def decode_image(data: bytes, *, max_pixels: int | None = None) -> DecodedImage:
    """Decode a PGM (P2/P5) or PNG image, recognised by its first bytes.

    Parameters
    ----------
    data : bytes
        The whole file.
    max_pixels : int, optional
        Refuse images with more pixels than this (checked from the header, before the
        pixel data is read).

    Returns
    -------
    DecodedImage
        ``pixels`` of shape (height, width, channels), top image row first.

    Raises
    ------
    InvalidMapError
        ``field="image"``: unknown format, corrupt or unsupported file.
    MapTooLargeError
        ``field="cells"``: more than ``max_pixels`` pixels.
    """
    data = bytes(data)
    if data.startswith(PNG_SIGNATURE):
        return decode_png(data, max_pixels=max_pixels)
    if data[:2] in (b"P2", b"P5"):
        return decode_pgm(data, max_pixels=max_pixels)
    raise _fail(
        f"unsupported image format (expected PGM P2/P5 or PNG); file starts with {data[:8]!r}",
        data[:8],
    )


# ---------------------------------------------------------------------------- PGM

# In the header a comment runs from "#" to the next CR or LF, even inside what looks like a
# token (netpbm's pm_getc), so "2#b" is the width 2 and then a comment.
_PGM_COMMENT = re.compile(rb"#[^\r\n]*")
_PGM_TOKEN = re.compile(rb"(?:\s|#[^\r\n]*)*([^\s#]+)")


def decode_pgm(data: bytes, *, max_pixels: int | None = None) -> DecodedImage:
    """Decode a PGM image, plain (``P2``) or raw (``P5``).

    Parameters
    ----------
    data : bytes
        The whole file; ``#`` comments are allowed in the header (and, for P2, between
        samples). As in netpbm, a comment runs to the next CR or LF even when glued to a
        value (``2#b``), and after maxval the CR or LF ending it delimits the raster.
    max_pixels : int, optional
        Refuse images with more pixels than this.

    Returns
    -------
    DecodedImage
        Mode ``"L"``, ``maxval`` from the header, shape (height, width, 1); dtype uint8
        if ``maxval < 256`` else uint16.

    Raises
    ------
    InvalidMapError
        ``field="image"``: bad magic, header, maxval, sample out of range or truncation.
    MapTooLargeError
        ``field="cells"``: more than ``max_pixels`` pixels.
    """
    data = bytes(data)
    magic = data[:2]
    if magic not in (b"P2", b"P5"):
        raise _fail(f"not a PGM P2/P5 file (magic {magic!r})", magic)
    pos = 2
    header: list[int] = []
    for name in ("width", "height", "maxval"):
        m = _PGM_TOKEN.match(data, pos)
        if m is None:
            raise _fail(f"PGM header truncated before {name}", name)
        token = m.group(1)
        if not token.isdigit():
            raise _fail(f"PGM {name} is not a decimal integer: {token[:20]!r}", token[:20])
        if len(token.lstrip(b"0")) > _MAX_DIGITS:  # int() refuses over 4300 digits
            raise _fail(f"PGM {name} has {len(token)} digits: out of range", token[:20])
        header.append(int(token))
        pos = m.end()
    width, height, maxval = header
    if width <= 0 or height <= 0:
        raise _fail(f"PGM size {width}x{height} is empty", (width, height))
    if not 1 <= maxval <= 65535:
        raise _fail(f"PGM maxval {maxval} is outside 1..65535", maxval)
    _check_size(width, height, max_pixels)
    n = width * height
    if magic == b"P5":
        # A comment glued to maxval ends at a CR or LF, which is then the one delimiter.
        if (comment := _PGM_COMMENT.match(data, pos)) is not None:
            pos = comment.end()
        if pos >= len(data) or not data[pos : pos + 1].isspace():
            raise _fail("PGM P5 header must end with one whitespace byte", data[pos : pos + 1])
        pos += 1
        nbytes = n * (1 if maxval < 256 else 2)
        raster = data[pos : pos + nbytes]
        if len(raster) < nbytes:
            raise _fail(f"PGM P5 raster truncated: {len(raster)} of {nbytes} bytes", len(raster))
        samples: NDArray[np.int64] = np.frombuffer(
            raster, dtype=np.uint8 if maxval < 256 else ">u2"
        ).astype(np.int64)
    else:
        body = _PGM_COMMENT.sub(b" ", data[pos:])
        tokens = body.split()
        if len(tokens) < n:
            raise _fail(f"PGM P2 raster truncated: {len(tokens)} of {n} samples", len(tokens))
        if len(tokens) > n:
            raise _fail(f"PGM P2 raster has {len(tokens)} samples, expected {n}", len(tokens))
        for i, tok in enumerate(tokens):
            if not tok.isdigit():
                raise _fail(f"PGM P2 sample {i} is not a decimal integer: {tok[:20]!r}", tok[:20])
            if len(tok) > _MAX_DIGITS and len(tok.lstrip(b"0")) > _MAX_DIGITS:  # > int64
                raise _fail(f"PGM P2 sample {i} = {tok[:20]!r} exceeds maxval {maxval}", tok[:20])
        # Digits that fit an int64 from here, so the bulk string-to-integer cast cannot fail.
        samples = np.array(tokens).astype(np.int64)

    bad = np.flatnonzero(samples > maxval)
    if bad.size:
        i = int(bad[0])
        raise _fail(f"PGM sample {i} = {int(samples[i])} exceeds maxval {maxval}", int(samples[i]))
    pixels = samples.reshape(height, width, 1)
    out = pixels.astype(np.uint8) if maxval < 256 else pixels.astype(np.uint16)
    return DecodedImage(pixels=out, mode="L", maxval=maxval)


# ---------------------------------------------------------------------------- PNG


@dataclass(frozen=True)
class _Header:
    width: int
    height: int
    depth: int
    colour: int
    channels: int
    interlace: int = 0


# Adam7's seven passes: (first column, first row, column step, row step).
_ADAM7: Final = ((0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4),
                 (1, 0, 2, 2), (0, 1, 1, 2))  # fmt: skip


def _passes(hdr: _Header) -> list[tuple[int, int, int, int, _Header]]:
    """The reduced images the pixel data holds, in order, with where their pixels go: one
    for a plain PNG, up to seven for Adam7 (a pass with no pixels has no bytes at all)."""
    if hdr.interlace == 0:
        return [(0, 0, 1, 1, hdr)]
    out = []
    for x0, y0, dx, dy in _ADAM7:
        w, h = -(-(hdr.width - x0) // dx), -(-(hdr.height - y0) // dy)
        if w > 0 and h > 0:
            out.append((x0, y0, dx, dy, replace(hdr, width=w, height=h, interlace=0)))
    return out


def _png_chunks(data: bytes) -> list[tuple[bytes, bytes]]:
    """Split a PNG into (type, payload) chunks, checking lengths and CRCs, up to IEND."""
    chunks: list[tuple[bytes, bytes]] = []
    pos = len(PNG_SIGNATURE)
    while True:
        if pos + 8 > len(data):
            raise _fail("PNG truncated (no IEND chunk)", pos)
        length, ctype = struct.unpack(">I4s", data[pos : pos + 8])
        if length > 0x7FFFFFFF or not ctype.isalpha():
            raise _fail(f"corrupt PNG chunk header at byte {pos}", ctype)
        end = pos + 8 + length
        if end + 4 > len(data):
            raise _fail(f"PNG chunk {ctype.decode('ascii')} truncated", ctype.decode("ascii"))
        payload = data[pos + 8 : end]
        (crc,) = struct.unpack(">I", data[end : end + 4])
        if zlib.crc32(ctype + payload) != crc:
            raise _fail(f"PNG chunk {ctype.decode('ascii')} has a bad CRC", ctype.decode("ascii"))
        chunks.append((ctype, payload))
        pos = end + 4
        if ctype == b"IEND":
            return chunks


def _png_header(payload: bytes) -> _Header:
    if len(payload) != 13:
        raise _fail(f"PNG IHDR has length {len(payload)}, expected 13", len(payload))
    width, height, depth, colour, compression, filtering, interlace = struct.unpack(
        ">IIBBBBB", payload
    )
    if width == 0 or height == 0 or width > 0x7FFFFFFF or height > 0x7FFFFFFF:
        raise _fail(f"PNG size {width}x{height} is invalid", (width, height))
    if colour not in _PNG_COLOUR_TYPES:
        raise _fail(f"unsupported PNG colour type {colour}", colour)
    names, depths = _PNG_COLOUR_TYPES[colour]
    if depth not in depths:
        raise _fail(f"unsupported PNG bit depth {depth} for colour type {colour}", depth)
    if compression != 0 or filtering != 0:
        raise _fail(
            f"unsupported PNG compression/filter method {compression}/{filtering}",
            (compression, filtering),
        )
    if interlace not in (0, 1):
        raise _fail(f"unknown PNG interlace method {interlace}", interlace)
    channels = 1 if names == "P" else len(names)
    return _Header(width, height, depth, colour, channels, interlace)


def decode_png(data: bytes, *, max_pixels: int | None = None) -> DecodedImage:
    """Decode a PNG, plain or Adam7-interlaced.

    Parameters
    ----------
    data : bytes
        The whole file. Chunk CRCs are verified; ancillary chunks other than ``tRNS`` are
        ignored.
    max_pixels : int, optional
        Refuse images with more pixels than this (before decompressing).

    Returns
    -------
    DecodedImage
        Shape (height, width, channels); uint16 for 16-bit images, else uint8. Palette
        images come back as RGB (RGBA if they carry ``tRNS``).

    Raises
    ------
    InvalidMapError
        ``field="image"``: bad signature, CRC, chunk order, zlib stream, filter type,
        palette index, interlace method; unsupported colour type/bit depth.
    MapTooLargeError
        ``field="cells"``: more than ``max_pixels`` pixels.
    """
    data = bytes(data)
    if not data.startswith(PNG_SIGNATURE):
        raise _fail(f"not a PNG file (signature {data[:8]!r})", data[:8])
    chunks = _png_chunks(data)
    if chunks[0][0] != b"IHDR":
        raise _fail(f"PNG must start with IHDR, not {chunks[0][0].decode('ascii')}", None)
    hdr = _png_header(chunks[0][1])
    _check_size(hdr.width, hdr.height, max_pixels)

    palette: NDArray[np.uint8] | None = None
    trns: bytes | None = None
    idat: list[bytes] = []
    for ctype, payload in chunks[1:]:
        if ctype == b"IHDR":
            raise _fail("PNG has more than one IHDR chunk", None)
        if ctype == b"PLTE":
            if len(payload) % 3 or not 3 <= len(payload) <= 768:
                raise _fail(f"PNG PLTE has invalid length {len(payload)}", len(payload))
            palette = np.frombuffer(payload, dtype=np.uint8).reshape(-1, 3)
        elif ctype == b"tRNS":
            trns = payload
        elif ctype == b"IDAT":
            idat.append(payload)
        elif ctype not in _KNOWN_CRITICAL and ctype[:1].isupper():
            name = ctype.decode("ascii")
            raise _fail(f"unsupported critical PNG chunk {name}", name)
    if not idat:
        raise _fail("PNG has no IDAT chunk", None)
    if hdr.colour == 3 and palette is None:
        raise _fail("palette PNG has no PLTE chunk", None)

    bits_per_pixel = hdr.depth * hdr.channels
    passes = _passes(hdr)
    strides = [(p.width * bits_per_pixel + 7) // 8 for *_, p in passes]
    expected = sum(p.height * (s + 1) for (*_, p), s in zip(passes, strides, strict=True))
    decomp = zlib.decompressobj()
    try:
        raw = decomp.decompress(b"".join(idat), expected + 1)
    except zlib.error as exc:
        raise _fail(f"corrupt PNG zlib stream ({exc})", str(exc)) from None
    if len(raw) != expected:
        what = "truncated" if len(raw) < expected else "longer than expected"
        raise _fail(f"PNG pixel data {what}: expected {expected} bytes", len(raw))

    parts = []
    at = 0
    for (x0, y0, dx, dy, sub), stride in zip(passes, strides, strict=True):
        size = sub.height * (stride + 1)
        scan = np.frombuffer(raw, dtype=np.uint8, count=size, offset=at).reshape(-1, stride + 1)
        at += size
        filters = scan[:, 0]
        bad = np.flatnonzero(filters > 4)
        if bad.size:
            row, ftype = int(bad[0]), int(filters[bad[0]])
            where = f"row {row}"
            if hdr.interlace:
                where += f" of Adam7 pass {_ADAM7.index((x0, y0, dx, dy)) + 1}"
            raise _fail(f"invalid PNG filter type {ftype} in {where}", ftype)
        rows = _unfilter(scan[:, 1:], filters, max(1, bits_per_pixel // 8))
        parts.append(_unpack_samples(rows, sub))
    if hdr.interlace:
        samples = np.empty((hdr.height, hdr.width, hdr.channels), dtype=np.uint16)
        for (x0, y0, dx, dy, _), part in zip(passes, parts, strict=True):
            samples[y0::dy, x0::dx] = part
    else:
        (samples,) = parts
    return _to_image(samples, hdr, palette, trns)


def _unfilter(scan: NDArray[np.uint8], filters: NDArray[np.uint8], bpp: int) -> NDArray[np.uint8]:
    """Undo the PNG scanline filters; ``scan`` is (height, stride) without filter bytes."""
    height, stride = scan.shape
    if int(filters.max()) <= 2:
        # None/Sub/Up only: each row is independent given the row above, and Sub is a
        # running sum per byte lane, so one vectorised pass per row suffices.
        out = np.empty_like(scan)
        prev = np.zeros(stride, dtype=np.uint8)
        for r in range(height):
            f = int(filters[r])
            line = scan[r]
            if f == 0:
                cur = line.copy()
            elif f == 2:
                cur = line + prev
            else:
                lanes = line.reshape(-1, bpp)
                cur = np.cumsum(lanes, axis=0, dtype=np.uint32).astype(np.uint8).reshape(-1)
            out[r] = cur
            prev = cur
        return out

    # Average/Paeth depend on the reconstructed left neighbour, so rows cannot be
    # vectorised. Pixel (r, i) needs only (r, i-1), (r-1, i) and (r-1, i-1): sweep the
    # anti-diagonals r + i = k, all pixels of one diagonal at once (height + width steps).
    n = stride // bpp
    filt = scan.reshape(height, n, bpp).astype(np.int16)
    recon = np.zeros((height + 1, n + 1, bpp), dtype=np.int16)  # zero top row/left column
    ftype = filters.astype(np.int16)
    for k in range(height + n - 1):
        rs = np.arange(max(0, k - n + 1), min(height - 1, k) + 1)
        cs = k - rs
        a = recon[rs + 1, cs]
        b = recon[rs, cs + 1]
        c = recon[rs, cs]
        fr = ftype[rs][:, None]
        pa = np.abs(b - c)
        pb = np.abs(a - c)
        pc = np.abs(a + b - 2 * c)
        paeth = np.where((pa <= pb) & (pa <= pc), a, np.where(pb <= pc, b, c))
        pred = np.where(
            fr == 0,
            0,
            np.where(fr == 1, a, np.where(fr == 2, b, np.where(fr == 3, (a + b) >> 1, paeth))),
        )
        recon[rs + 1, cs + 1] = (filt[rs, cs] + pred) & 0xFF
    return recon[1:, 1:].astype(np.uint8).reshape(height, stride)


def _unpack_samples(rows: NDArray[np.uint8], hdr: _Header) -> NDArray[np.uint16]:
    """Scanline bytes -> samples of shape (height, width, channels), as uint16."""
    h, w, ch = hdr.height, hdr.width, hdr.channels
    if hdr.depth == 8:
        return rows.reshape(h, w, ch).astype(np.uint16)
    if hdr.depth == 16:
        return rows.view(">u2").reshape(h, w, ch).astype(np.uint16)
    # Sub-byte depths (one channel): split each byte into 8/depth big-endian fields.
    d = hdr.depth
    bits = np.unpackbits(rows, axis=1).reshape(h, -1, d)
    weights = (1 << np.arange(d - 1, -1, -1)).astype(np.uint16)
    values: NDArray[np.uint16] = (bits.astype(np.uint16) * weights).sum(axis=2, dtype=np.uint16)
    return values[:, :w].reshape(h, w, 1)


def _to_image(
    samples: NDArray[np.uint16],
    hdr: _Header,
    palette: NDArray[np.uint8] | None,
    trns: bytes | None,
) -> DecodedImage:
    maxval = (1 << hdr.depth) - 1
    names = _PNG_COLOUR_TYPES[hdr.colour][0]
    if names == "P":
        assert palette is not None
        idx = samples[:, :, 0]
        top = int(idx.max())
        if top >= len(palette):
            raise _fail(f"palette index {top} out of range ({len(palette)} entries)", top)
        if trns is None:
            return DecodedImage(pixels=palette[idx], mode="RGB", maxval=255)
        alpha = np.full(len(palette), 255, dtype=np.uint8)
        k = min(len(trns), len(palette))
        alpha[:k] = np.frombuffer(trns[:k], dtype=np.uint8)
        rgba = np.concatenate([palette, alpha[:, None]], axis=1)
        return DecodedImage(pixels=rgba[idx], mode="RGBA", maxval=255)

    if trns is not None and names in ("L", "RGB"):
        need = 2 * len(names)
        if len(trns) == need:
            key = np.array(struct.unpack(f">{len(names)}H", trns), dtype=np.uint16)
            opaque = ~np.all(samples == key, axis=2, keepdims=True)
            alpha = np.where(opaque, maxval, 0).astype(np.uint16)
            samples = np.concatenate([samples, alpha], axis=2)
            names += "A"
    out = samples if hdr.depth == 16 else samples.astype(np.uint8)
    return DecodedImage(pixels=out, mode=names, maxval=maxval)


# ---------------------------------------------------------------------------- encoders


def _chunk(ctype: bytes, payload: bytes) -> bytes:
    return (
        struct.pack(">I", len(payload))
        + ctype
        + payload
        + struct.pack(">I", zlib.crc32(ctype + payload))
    )


def _as_uint8(array: ArrayLike, ndim: int, channels: int | None) -> NDArray[np.uint8]:
    arr = np.asarray(array)
    shape = "(height, width)" if channels is None else f"(height, width, {channels})"
    if arr.ndim != ndim or (channels is not None and arr.shape[2] != channels):
        raise InvalidParameterError(
            f"array must have shape {shape}, got {arr.shape}", field="array", value=arr.shape
        )
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise InvalidParameterError(f"array is empty: {arr.shape}", field="array", value=arr.shape)
    if arr.dtype.kind not in "iu":
        raise InvalidParameterError(
            f"array must hold integers 0..255, got dtype {arr.dtype}",
            field="array",
            value=str(arr.dtype),
        )
    lo, hi = int(arr.min()), int(arr.max())
    if lo < 0 or hi > 255:
        bad = lo if lo < 0 else hi
        raise InvalidParameterError(
            f"array values must be within 0..255, found {bad}", field="array", value=bad
        )
    return np.ascontiguousarray(arr, dtype=np.uint8)


def _encode_png(pixels: NDArray[np.uint8], colour: int) -> bytes:
    h, w = pixels.shape[:2]
    rows = pixels.reshape(h, -1).astype(np.int16)
    # "Up" filter on every row (row 0 sees a zero row above): cheap and good for the
    # smooth gradients of heat maps.
    up = np.empty_like(rows)
    up[0] = rows[0]
    up[1:] = rows[1:] - rows[:-1]
    scan = np.empty((h, rows.shape[1] + 1), dtype=np.uint8)
    scan[:, 0] = 2
    scan[:, 1:] = (up & 0xFF).astype(np.uint8)
    ihdr = struct.pack(">IIBBBBB", w, h, 8, colour, 0, 0, 0)
    return (
        PNG_SIGNATURE
        + _chunk(b"IHDR", ihdr)
        + _chunk(b"IDAT", zlib.compress(scan.tobytes(), 6))
        + _chunk(b"IEND", b"")
    )


def encode_png_gray8(array: ArrayLike) -> bytes:
    """Encode an 8-bit greyscale PNG.

    Parameters
    ----------
    array : array_like of int, shape (height, width)
        Grey levels 0..255; row 0 is the top of the picture.

    Returns
    -------
    bytes
        A complete PNG file (colour type 0, bit depth 8).

    Raises
    ------
    InvalidParameterError
        ``field="array"``: wrong shape, empty, non-integer dtype or values outside 0..255.
    """
    return _encode_png(_as_uint8(array, 2, None), 0)


def encode_png_rgb8(array: ArrayLike) -> bytes:
    """Encode an 8-bit RGB PNG.

    Parameters
    ----------
    array : array_like of int, shape (height, width, 3)
        Red, green, blue 0..255; row 0 is the top of the picture.

    Returns
    -------
    bytes
        A complete PNG file (colour type 2, bit depth 8).

    Raises
    ------
    InvalidParameterError
        ``field="array"``: wrong shape, empty, non-integer dtype or values outside 0..255.
    """
    return _encode_png(_as_uint8(array, 3, 3), 2)
