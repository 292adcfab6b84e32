"""The PGM/PNG codecs of planner_core._images, cross-checked against Pillow.

Pillow is the oracle here only: it writes the files our decoder reads (and reads the files
our encoders write). Colour types Pillow cannot write (16-bit grey+alpha/RGB/RGBA, a
forced filter per row, interlacing, corrupt files) are built by ``make_png`` below, whose
forward filters are written independently of the decoder.
"""

from __future__ import annotations

import io
import struct
import zlib

import numpy as np
import pytest
from PIL import Image

from planner_core._images import (
    decode_image,
    decode_pgm,
    decode_png,
    encode_png_gray8,
    encode_png_rgb8,
)
from planner_core.errors import InvalidMapError, InvalidParameterError, MapTooLargeError

RNG_SEED = 20240611


def pil_bytes(img: Image.Image, fmt: str = "PNG", **kw: object) -> bytes:
    buf = io.BytesIO()
    img.save(buf, fmt, **kw)
    return buf.getvalue()


def test_image(shape: tuple[int, ...], seed: int = RNG_SEED) -> np.ndarray:
    """Half smooth gradient, half noise: makes Pillow's adaptive filter pick every type."""
    rng = np.random.default_rng(seed)
    h, w = shape[:2]
    grad = (np.add.outer(np.arange(h) * 3, np.arange(w) * 5) % 256).astype(np.uint8)
    if len(shape) == 3:
        grad = np.repeat(grad[:, :, None], shape[2], axis=2)
        grad = (grad + np.arange(shape[2], dtype=np.uint8) * 40).astype(np.uint8)
    noise = rng.integers(0, 256, size=shape, dtype=np.uint8)
    out = grad.copy()
    out[h // 2 :] = noise[h // 2 :]
    return out


test_image.__test__ = False  # type: ignore[attr-defined]


# ---------------------------------------------------------------- a reference PNG writer


def _paeth(a: int, b: int, c: int) -> int:
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    if pa <= pb and pa <= pc:
        return a
    return b if pb <= pc else c


def _filter_row(row: bytes, prev: bytes, ftype: int, bpp: int) -> bytes:
    out = bytearray(len(row))
    for i, x in enumerate(row):
        a = row[i - bpp] if i >= bpp else 0
        b = prev[i]
        c = prev[i - bpp] if i >= bpp else 0
        pred = [0, a, b, (a + b) // 2, _paeth(a, b, c)][ftype]
        out[i] = (x - pred) % 256
    return bytes(out)


def chunk(ctype: bytes, payload: bytes) -> bytes:
    return (
        struct.pack(">I", len(payload))
        + ctype
        + payload
        + struct.pack(">I", zlib.crc32(ctype + payload))
    )


def make_png(
    samples: np.ndarray,
    depth: int,
    colour: int,
    filters: list[int] | int = 0,
    *,
    palette: bytes | None = None,
    trns: bytes | None = None,
    interlace: int = 0,
    extra_chunks: list[tuple[bytes, bytes]] = (),  # type: ignore[assignment]
) -> bytes:
    """Write a PNG from (h, w, ch) samples with the given per-row filter types; with
    ``interlace=1`` as Adam7's passes, each filtered on its own (``filters`` an int)."""
    h, w = samples.shape[:2]
    ihdr = struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, interlace)
    body = chunk(b"IHDR", ihdr)
    if palette is not None:
        body += chunk(b"PLTE", palette)
    if trns is not None:
        body += chunk(b"tRNS", trns)
    for ctype, payload in extra_chunks:
        body += chunk(ctype, payload)
    if interlace == 1:
        assert isinstance(filters, int)
        raw = b"".join(
            _scanlines(samples[y0::dy, x0::dx], depth, filters)
            for x0, y0, dx, dy in ADAM7
            if samples[y0::dy, x0::dx].size
        )
    else:
        raw = _scanlines(samples, depth, filters)
    body += chunk(b"IDAT", zlib.compress(raw))
    return b"\x89PNG\r\n\x1a\n" + body + chunk(b"IEND", b"")


# Written out here, not imported: the test's own reading of the PNG specification.
ADAM7 = [(0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4), (1, 0, 2, 2),
         (0, 1, 1, 2)]  # fmt: skip


def _scanlines(samples: np.ndarray, depth: int, filters: list[int] | int) -> bytes:
    h, w = samples.shape[:2]
    ch = samples.shape[2] if samples.ndim == 3 else 1
    flat = samples.reshape(h, w * ch)
    if depth == 16:
        rows = [flat[r].astype(">u2").tobytes() for r in range(h)]
    elif depth == 8:
        rows = [flat[r].astype(np.uint8).tobytes() for r in range(h)]
    else:
        per = 8 // depth
        rows = []
        for r in range(h):
            vals = list(flat[r]) + [0] * (-w % per)
            packed = bytearray()
            for i in range(0, len(vals), per):
                byte = 0
                for v in vals[i : i + per]:
                    byte = (byte << depth) | int(v)
                packed.append(byte)
            rows.append(bytes(packed))
    bpp = max(1, depth * ch // 8)
    ftypes = filters if isinstance(filters, list) else [filters] * h
    raw = bytearray()
    prev = bytes(len(rows[0]))
    for row, f in zip(rows, ftypes, strict=True):
        raw.append(f)
        raw += _filter_row(row, prev, f, bpp)
        prev = row
    return bytes(raw)


def idat_filters(png: bytes) -> set[int]:
    """Filter types used by a (non-interlaced, 8-bit) PNG, read from its IDAT."""
    w, h, depth, colour = struct.unpack(">IIBB", png[16:26])
    ch = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}[colour]
    stride = (w * ch * depth + 7) // 8
    pos, data = 8, b""
    while pos < len(png):
        (n,) = struct.unpack(">I", png[pos : pos + 4])
        if png[pos + 4 : pos + 8] == b"IDAT":
            data += png[pos + 8 : pos + 8 + n]
        pos += 12 + n
    raw = zlib.decompress(data)
    return {raw[r * (stride + 1)] for r in range(h)}


# ---------------------------------------------------------------- Pillow-written PNGs


@pytest.mark.parametrize(
    ("mode", "shape"),
    [
        ("L", (37, 41)),
        ("LA", (23, 29, 2)),
        ("RGB", (31, 17, 3)),
        ("RGBA", (19, 33, 4)),
    ],
)
def test_png_8bit_from_pillow(mode: str, shape: tuple[int, ...]) -> None:
    arr = test_image(shape)
    png = pil_bytes(Image.fromarray(arr, mode))
    img = decode_png(png)
    assert img.mode == mode
    assert img.maxval == 255
    assert img.pixels.dtype == np.uint8
    assert img.pixels.shape == (shape[0], shape[1], len(mode))
    np.testing.assert_array_equal(img.pixels.reshape(shape), arr)


def test_pillow_uses_average_and_paeth_filters() -> None:
    """Guards the previous test: Pillow's adaptive filtering exercises the slow path."""
    png = pil_bytes(Image.fromarray(test_image((37, 41, 3)), "RGB"))
    assert {3, 4} & idat_filters(png)


def test_png_16bit_grey_from_pillow() -> None:
    rng = np.random.default_rng(RNG_SEED)
    arr = rng.integers(0, 65536, size=(21, 34), dtype=np.uint16)
    arr[0, 0], arr[0, 1] = 0, 65535
    png = pil_bytes(Image.fromarray(arr))
    assert png[24:26] == b"\x10\x00"  # bit depth 16, greyscale
    img = decode_image(png)
    assert (img.mode, img.maxval, img.pixels.dtype) == ("L", 65535, np.uint16)
    np.testing.assert_array_equal(img.pixels[:, :, 0], arr)


@pytest.mark.parametrize("bits", [1, 2, 4])
def test_png_subbyte_grey_from_pillow(bits: int) -> None:
    rng = np.random.default_rng(bits)
    levels = (1 << bits) - 1
    arr = (rng.integers(0, levels + 1, size=(13, 27)) * (255 // levels)).astype(np.uint8)
    png = pil_bytes(Image.fromarray(arr, "L"), bits=bits)
    assert png[24] == bits
    img = decode_png(png)
    assert (img.mode, img.maxval) == ("L", levels)
    expected = np.asarray(Image.open(io.BytesIO(png)).convert("L"))
    np.testing.assert_array_equal(img.pixels[:, :, 0].astype(int) * (255 // levels), expected)


def test_png_1bit_mode_1_from_pillow() -> None:
    rng = np.random.default_rng(1)
    arr = rng.random((11, 19)) < 0.5
    png = pil_bytes(Image.fromarray(arr))
    img = decode_png(png)
    assert (img.mode, img.maxval) == ("L", 1)
    np.testing.assert_array_equal(img.pixels[:, :, 0].astype(bool), arr)


@pytest.mark.parametrize("colours", [2, 4, 16, 200])
@pytest.mark.parametrize("transparent", [False, True])
def test_png_palette_from_pillow(colours: int, transparent: bool) -> None:
    rng = np.random.default_rng(colours)
    idx = rng.integers(0, colours, size=(15, 22), dtype=np.uint8)
    pal = rng.integers(0, 256, size=(colours, 3), dtype=np.uint8)
    im = Image.fromarray(idx, "P")
    im.putpalette(pal.tobytes())
    kw: dict[str, object] = {}
    if transparent:
        kw["transparency"] = bytes(rng.integers(0, 256, size=colours, dtype=np.uint8))
    png = pil_bytes(im, **kw)
    expected_bits = 1 if colours <= 2 else 2 if colours <= 4 else 4 if colours <= 16 else 8
    assert png[24:26] == bytes([expected_bits, 3])
    img = decode_png(png)
    oracle = Image.open(io.BytesIO(png)).convert("RGBA" if transparent else "RGB")
    assert img.mode == oracle.mode
    np.testing.assert_array_equal(img.pixels, np.asarray(oracle))


# ---------------------------------------------------------------- hand-built PNGs


@pytest.mark.parametrize("ftype", [0, 1, 2, 3, 4, "mixed"])
@pytest.mark.parametrize(
    ("colour", "depth", "channels"),
    [
        (0, 8, 1),
        (0, 16, 1),
        (0, 2, 1),
        (0, 4, 1),
        (2, 8, 3),
        (2, 16, 3),
        (4, 8, 2),
        (4, 16, 2),
        (6, 8, 4),
        (6, 16, 4),
    ],
)
def test_png_every_filter_type(ftype: int | str, colour: int, depth: int, channels: int) -> None:
    rng = np.random.default_rng(depth * 10 + colour)
    h, w = 9, 11
    samples = rng.integers(0, 1 << depth, size=(h, w, channels)).astype(np.uint16)
    filters = list(rng.integers(0, 5, size=h)) if ftype == "mixed" else int(ftype)
    png = make_png(samples, depth, colour, filters)
    img = decode_png(png)
    assert img.maxval == (1 << depth) - 1
    assert img.pixels.dtype == (np.uint16 if depth == 16 else np.uint8)
    np.testing.assert_array_equal(img.pixels, samples)


@pytest.mark.parametrize("ftype", [0, 1, 2, 3, 4])
@pytest.mark.parametrize(
    ("colour", "depth", "channels", "shape"),
    [(0, 8, 1, (9, 11)), (0, 1, 1, (13, 10)), (0, 4, 1, (3, 2)), (2, 16, 3, (8, 8)),
     (6, 8, 4, (1, 1)), (4, 8, 2, (5, 17)), (0, 2, 1, (2, 9))],
)  # fmt: skip
def test_png_adam7_interlaced(
    ftype: int, colour: int, depth: int, channels: int, shape: tuple[int, int]
) -> None:
    # Interlaced PNGs were refused (an audit); map_server reads them. Shapes include
    # images too small for some passes, which then have no bytes at all.
    rng = np.random.default_rng(depth * 100 + colour * 10 + ftype)
    samples = rng.integers(0, 1 << depth, size=(*shape, channels)).astype(np.uint16)
    png = make_png(samples, depth, colour, ftype, interlace=1)
    np.testing.assert_array_equal(decode_png(png).pixels, samples)
    if depth == 8:  # Pillow reads the same file to the same pixels
        pil = np.asarray(Image.open(io.BytesIO(png)))
        np.testing.assert_array_equal(pil.reshape(samples.shape), samples)


def test_png_adam7_palette_and_errors_name_the_pass() -> None:
    pal = bytes(range(12))
    idx = np.random.default_rng(3).integers(0, 4, size=(7, 6, 1))
    img = decode_png(make_png(idx, 2, 3, 4, palette=pal, interlace=1))
    np.testing.assert_array_equal(
        img.pixels, np.frombuffer(pal, np.uint8).reshape(4, 3)[idx[..., 0]]
    )
    # Pass 1 of a 2x2 image is one pixel: 2 bytes (filter, grey). A filter type of 9 there.
    grey = np.zeros((2, 2, 1), dtype=np.uint16)
    good = make_png(grey, 8, 0, 0, interlace=1)
    raw = bytearray(zlib.decompress(good[41:-16]))
    raw[0] = 9
    bad = good[:33] + chunk(b"IDAT", zlib.compress(bytes(raw))) + chunk(b"IEND", b"")
    with pytest.raises(InvalidMapError, match="filter type 9 in row 0 of Adam7 pass 1"):
        decode_png(bad)


@pytest.mark.parametrize("ftype", [1, 3, 4])
def test_png_palette_subbyte_filters(ftype: int) -> None:
    pal = bytes(range(12))  # 4 colours
    idx = np.random.default_rng(ftype).integers(0, 4, size=(5, 13, 1))
    img = decode_png(make_png(idx, 2, 3, ftype, palette=pal))
    np.testing.assert_array_equal(
        img.pixels, np.frombuffer(pal, np.uint8).reshape(4, 3)[idx[..., 0]]
    )


def test_png_grey_and_rgb_trns_become_alpha() -> None:
    grey = np.array([[0, 7], [7, 255]], dtype=np.uint16)[..., None]
    img = decode_png(make_png(grey, 8, 0, 0, trns=struct.pack(">H", 7)))
    assert img.mode == "LA"
    np.testing.assert_array_equal(img.pixels[..., 1], [[255, 0], [0, 255]])
    rgb = np.array([[[1, 2, 3], [3, 2, 1]]], dtype=np.uint16)
    img = decode_png(make_png(rgb, 16, 2, 0, trns=struct.pack(">3H", 3, 2, 1)))
    assert img.mode == "RGBA"
    np.testing.assert_array_equal(img.pixels[..., 3], [[65535, 0]])


def test_png_ancillary_chunks_are_skipped_and_idat_may_be_split() -> None:
    samples = test_image((8, 8))[..., None]
    png = make_png(samples, 8, 0, 2, extra_chunks=[(b"tEXt", b"Comment\0hello")])
    np.testing.assert_array_equal(decode_png(png).pixels, samples)
    # Same image, IDAT split in three.
    raw = zlib.compress(b"".join(b"\0" + bytes(r) for r in samples[..., 0]))
    parts = [raw[:5], raw[5:9], raw[9:]]
    ihdr = struct.pack(">IIBBBBB", 8, 8, 8, 0, 0, 0, 0)
    split = (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + b"".join(chunk(b"IDAT", p) for p in parts)
        + chunk(b"IEND", b"")
    )
    np.testing.assert_array_equal(decode_image(split).pixels, samples)


def _good_png() -> bytes:
    return make_png(np.zeros((4, 4, 1), dtype=np.uint16), 8, 0, 0)


def _with_bad_crc() -> bytes:
    png = bytearray(_good_png())
    png[29] ^= 0xFF  # inside the IHDR CRC
    return bytes(png)


def _corrupt_zlib() -> bytes:
    ihdr = struct.pack(">IIBBBBB", 4, 4, 8, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", b"not zlib at all")
        + chunk(b"IEND", b"")
    )


def _short_idat() -> bytes:
    ihdr = struct.pack(">IIBBBBB", 4, 4, 8, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(b"\0" * 7))
        + chunk(b"IEND", b"")
    )


def _bad_filter() -> bytes:
    ihdr = struct.pack(">IIBBBBB", 2, 2, 8, 0, 0, 0, 0)
    raw = b"\0\1\2" + b"\x07\1\2"
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(raw))
        + chunk(b"IEND", b"")
    )


@pytest.mark.parametrize(
    ("data", "reason", "value"),
    [
        pytest.param(
            make_png(np.zeros((4, 4, 1), dtype=np.uint16), 8, 0, 0, interlace=2),
            "interlace method 2",
            2,
            id="interlace-method",
        ),
        pytest.param(
            make_png(np.zeros((4, 4, 1), dtype=np.uint16), 8, 0, 0, interlace=1)[:33]
            + make_png(np.zeros((4, 4, 1), dtype=np.uint16), 8, 0, 0)[33:],
            "truncated",
            None,
            id="plain-data-as-adam7",
        ),
        pytest.param(_with_bad_crc(), "bad CRC", "IHDR", id="crc"),
        pytest.param(_good_png()[:-12], "no IEND", None, id="truncated"),
        pytest.param(_good_png()[:40], "truncated", None, id="truncated-chunk"),
        pytest.param(_corrupt_zlib(), "zlib", None, id="zlib"),
        pytest.param(_short_idat(), "truncated", 7, id="short-data"),
        pytest.param(_bad_filter(), "filter type 7", 7, id="filter"),
        pytest.param(
            b"\x89PNG\r\n\x1a\n"
            + chunk(b"IHDR", struct.pack(">IIBBBBB", 2, 2, 4, 2, 0, 0, 0))
            + chunk(b"IEND", b""),
            "bit depth 4",
            4,
            id="depth",
        ),
        pytest.param(
            b"\x89PNG\r\n\x1a\n"
            + chunk(b"IHDR", struct.pack(">IIBBBBB", 2, 2, 8, 5, 0, 0, 0))
            + chunk(b"IEND", b""),
            "colour type 5",
            5,
            id="colour-type",
        ),
        pytest.param(
            make_png(np.zeros((2, 2, 1), dtype=np.uint16), 8, 3, 0), "no PLTE", None, id="no-plte"
        ),
        pytest.param(
            make_png(np.full((2, 2, 1), 3, dtype=np.uint16), 8, 3, 0, palette=b"\0" * 6),
            "palette index 3",
            3,
            id="palette-index",
        ),
        pytest.param(
            make_png(np.zeros((2, 2, 1), dtype=np.uint16), 8, 0, 0, extra_chunks=[(b"ZZZZ", b"")]),
            "critical PNG chunk ZZZZ",
            "ZZZZ",
            id="critical-chunk",
        ),
        pytest.param(b"GIF89a....", "unsupported image format", b"GIF89a..", id="format"),
        pytest.param(b"P6\n1 1\n255\n\0\0\0", "unsupported image format", b"P6\n1 1\n2", id="ppm"),
    ],
)
def test_png_and_format_errors(data: bytes, reason: str, value: object) -> None:
    with pytest.raises(InvalidMapError) as info:
        decode_image(data)
    err = info.value
    assert type(err) is InvalidMapError
    assert err.field == "image"
    assert reason in err.message
    assert "image" in err.message
    if value is not None:
        assert err.value == value


def test_png_max_pixels_checked_before_decompressing() -> None:
    ihdr = struct.pack(">IIBBBBB", 100000, 100000, 8, 0, 0, 0, 0)
    data = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IEND", b"")
    with pytest.raises(MapTooLargeError) as info:
        decode_image(data, max_pixels=1000)
    assert info.value.field == "cells"
    assert info.value.value == 10**10
    assert "10000000000" in info.value.message and "1000" in info.value.message


# ---------------------------------------------------------------- PGM


@pytest.mark.parametrize("maxval", [1, 15, 255, 256, 1000, 65535])
def test_pgm_p5_and_p2(maxval: int) -> None:
    rng = np.random.default_rng(maxval)
    arr = rng.integers(0, maxval + 1, size=(7, 12))
    arr[0, 0] = maxval
    dtype = ">u1" if maxval < 256 else ">u2"
    p5 = f"P5\n# a comment\n12 7\n{maxval}\n".encode() + arr.astype(dtype).tobytes()
    text = "\n".join(" ".join(str(v) for v in row) for row in arr)
    p2 = f"P2 # comment after magic\n12\t7 {maxval}\n# inside\n{text}\n".encode()
    for data in (p5, p2):
        img = decode_pgm(data)
        assert (img.mode, img.maxval) == ("L", maxval)
        assert img.pixels.dtype == (np.uint8 if maxval < 256 else np.uint16)
        np.testing.assert_array_equal(img.pixels[:, :, 0], arr)
        np.testing.assert_array_equal(decode_image(data).pixels, img.pixels)


@pytest.mark.parametrize("mode", ["L", "I;16"])
def test_pgm_from_pillow(mode: str) -> None:
    rng = np.random.default_rng(5)
    if mode == "L":
        arr = rng.integers(0, 256, size=(9, 14), dtype=np.uint8)
    else:
        arr = rng.integers(0, 65536, size=(9, 14), dtype=np.uint16)
    data = pil_bytes(Image.fromarray(arr), "PPM")
    assert data.startswith(b"P5")
    np.testing.assert_array_equal(decode_image(data).pixels[:, :, 0], arr)


def test_pgm_p2_read_back_by_pillow() -> None:
    arr = np.arange(20).reshape(4, 5) * 13
    data = ("P2\n5 4\n255\n" + " ".join(map(str, arr.ravel())) + "\n").encode()
    np.testing.assert_array_equal(
        decode_pgm(data).pixels[:, :, 0], np.asarray(Image.open(io.BytesIO(data)))
    )


@pytest.mark.parametrize(
    ("data", "reason", "value"),
    [
        (b"P5\n2 2\n0\n\0\0\0\0", "maxval 0", 0),
        (b"P5\n2 2\n70000\n" + b"\0" * 8, "maxval 70000", 70000),
        (b"P5\n2 2\n255\n\0\0\0", "truncated", 3),
        (b"P5\n2 2\n10\n\0\0\x0b\0", "exceeds maxval 10", 11),
        (b"P2\n2 2\n10\n0 1 2", "truncated", 3),
        (b"P2\n2 2\n10\n0 1 2 3 4", "5 samples", 5),
        (b"P2\n2 2\n10\n0 1 x 3", "not a decimal", b"x"),
        (b"P2\n2 2\n10\n0 1 12 3", "exceeds maxval 10", 12),
        (b"P5\n0 2\n255\n", "empty", (0, 2)),
        (b"P5\n2", "truncated before height", "height"),
        (b"P5\n2 -2\n255\n", "height is not a decimal", b"-2"),
        (b"P5\n2 2\n255#no raster", "one whitespace byte", b""),
        # Regressions: int() refused the 5000-digit header value (ValueError), and the
        # bulk cast of a 20-digit sample overflowed int64 (OverflowError, a 500 from the
        # service's POST /v1/maps).
        (b"P5\n" + b"9" * 5000 + b" 2\n255\n", "width has 5000 digits", b"9" * 20),
        (b"P2\n2 1\n255\n" + b"9" * 20 + b" 0", "exceeds maxval 255", b"9" * 20),
        (b"P2\n2 1\n255\n" + b"9" * 18 + b" 0", "exceeds maxval 255", 10**18 - 1),
    ],
)
def test_pgm_errors(data: bytes, reason: str, value: object) -> None:
    with pytest.raises(InvalidMapError) as info:
        decode_image(data)
    assert info.value.field == "image"
    assert reason in info.value.message
    assert info.value.value == value


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        (b"P2\n2#b\n1\n15\n0 15", [[0, 15]]),
        (b"P5 2 1 255#c\n..", [[46, 46]]),
        (b"P5#m\n2#w\n1#h\n255#v\n\0\7", [[0, 7]]),
        # The CR ending the comment is the one delimiter, so the LF is a sample (netpbm).
        (b"P5 2 1 255#c\r\n.", [[10, 46]]),
        # After the delimiter, a "#" is raster data, not a comment.
        (b"P5 2 1 255\n#c", [[35, 99]]),
    ],
)
def test_pgm_header_comment_glued_to_a_value(data: bytes, expected: list[list[int]]) -> None:
    # Regression: the tokenizer took "2#b" for the width and refused it.
    assert decode_pgm(data).pixels[:, :, 0].tolist() == expected


def test_pgm_p2_leading_zeros_are_digits_not_size() -> None:
    img = decode_image(b"P2\n2 1\n255\n" + b"0" * 30 + b"255 0000007")
    assert img.pixels[:, :, 0].tolist() == [[255, 7]]


def test_pgm_max_pixels() -> None:
    with pytest.raises(MapTooLargeError) as info:
        decode_pgm(b"P5\n300 300\n255\n", max_pixels=89999)
    assert (info.value.field, info.value.value) == ("cells", 90000)


# ---------------------------------------------------------------- encoders


@pytest.mark.parametrize("shape", [(1, 1), (3, 250), (64, 48)])
def test_encode_png_gray8_read_by_pillow(shape: tuple[int, int]) -> None:
    arr = test_image(shape)
    png = encode_png_gray8(arr)
    im = Image.open(io.BytesIO(png))
    assert im.mode == "L"
    np.testing.assert_array_equal(np.asarray(im), arr)
    np.testing.assert_array_equal(decode_png(png).pixels[:, :, 0], arr)


@pytest.mark.parametrize("shape", [(1, 1, 3), (5, 130, 3), (40, 33, 3)])
def test_encode_png_rgb8_read_by_pillow(shape: tuple[int, int, int]) -> None:
    arr = test_image(shape).astype(np.int64)  # any integer dtype is fine
    png = encode_png_rgb8(arr)
    im = Image.open(io.BytesIO(png))
    assert im.mode == "RGB"
    np.testing.assert_array_equal(np.asarray(im), arr)
    np.testing.assert_array_equal(decode_png(png).pixels, arr)


def test_encoders_do_not_mutate_input() -> None:
    arr = test_image((6, 6, 3))
    before = arr.copy()
    encode_png_rgb8(arr)
    encode_png_gray8(arr[:, :, 0])
    np.testing.assert_array_equal(arr, before)


@pytest.mark.parametrize(
    ("encoder", "array", "value"),
    [
        (encode_png_gray8, np.zeros((2, 2, 3), dtype=np.uint8), (2, 2, 3)),
        (encode_png_gray8, np.zeros((0, 2), dtype=np.uint8), (0, 2)),
        (encode_png_gray8, np.zeros((2, 2)), "float64"),
        (encode_png_gray8, np.array([[0, 256]]), 256),
        (encode_png_gray8, np.array([[-1, 0]]), -1),
        (encode_png_rgb8, np.zeros((2, 2), dtype=np.uint8), (2, 2)),
        (encode_png_rgb8, np.zeros((2, 2, 4), dtype=np.uint8), (2, 2, 4)),
    ],
)
def test_encoder_errors(encoder: object, array: np.ndarray, value: object) -> None:
    with pytest.raises(InvalidParameterError) as info:
        encoder(array)  # type: ignore[operator]
    assert info.value.field == "array"
    assert info.value.value == value
    assert str(value) in info.value.message
