"""The pixel size of an encoded image from its header, without decoding it.

Used to refuse decompression bombs and to bound the decoded bytes in flight before
OpenCV allocates them. Knows PNG, JPEG, BMP and TIFF (the formats
:data:`seqslam_rs.io.IMAGE_EXTENSIONS` lists); anything else, or a damaged header, gives
``None`` (the decoder then reports it).
"""

from __future__ import annotations

import struct

__all__ = ["image_size"]


def image_size(data: bytes | memoryview) -> tuple[int, int] | None:
    """``(width, height)`` in pixels from the header of an encoded image, or ``None`` when
    the format is not one of PNG, JPEG, BMP, TIFF or the header is damaged."""
    b = bytes(data[:64]) if len(data) > 64 else bytes(data)
    try:
        if b.startswith(b"\x89PNG\r\n\x1a\n") and b[12:16] == b"IHDR":
            w, h = struct.unpack(">II", b[16:24])
            return w, h
        if b.startswith(b"BM") and len(b) >= 26:
            w, h = struct.unpack("<ii", b[18:26])
            return abs(w), abs(h)  # a negative height means top-down rows
        if b[:4] in (b"II*\x00", b"MM\x00*"):
            return _tiff(data)
        if b.startswith(b"\xff\xd8"):
            return _jpeg(data)
    except (struct.error, IndexError):
        return None
    return None


def _jpeg(data: bytes | memoryview) -> tuple[int, int] | None:
    i, n = 2, len(data)
    while i + 4 <= n:
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0x01, *range(0xD0, 0xD8)):  # markers without a length
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2 : i + 4])
        # SOF0..SOF15 except DHT (C4), JPG (C8) and DAC (CC) carry the frame size.
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            h, w = struct.unpack(">HH", data[i + 5 : i + 9])
            return w, h
        if length < 2:
            return None
        i += 2 + length
    return None


def _tiff(data: bytes | memoryview) -> tuple[int, int] | None:
    end = "<" if data[:2] == b"II" else ">"
    (ifd,) = struct.unpack(end + "I", data[4:8])
    (count,) = struct.unpack(end + "H", data[ifd : ifd + 2])
    size: dict[int, int] = {}
    for k in range(min(count, 4096)):
        e = ifd + 2 + 12 * k
        tag, typ = struct.unpack(end + "HH", data[e : e + 4])
        if tag in (256, 257):  # ImageWidth, ImageLength: SHORT (3) or LONG (4)
            if typ == 3:
                (v,) = struct.unpack(end + "H", data[e + 8 : e + 10])
            elif typ == 4:
                (v,) = struct.unpack(end + "I", data[e + 8 : e + 12])
            else:
                return None
            size[tag] = v
            if len(size) == 2:
                return size[256], size[257]
    return None
