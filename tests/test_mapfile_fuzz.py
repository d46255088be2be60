"""Seeded fuzz tests of the map file loader: every truncation, thousands of byte flips,
crafted headers with a valid checksum, foreign files. Each must be a ValueError naming the
file, and no damaged map may load (let alone with altered parameters)."""

from __future__ import annotations

import hashlib
import json
import os
import struct
import sys

import numpy as np
import pytest

from seqslam_rs import Params
from seqslam_rs.online import Map

MAGIC = b"SEQSLAM-MAP\n"


def _map(n: int = 6, positions: bool = True) -> Map:
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (n, 8, 16), dtype=np.uint8)
    return Map.from_frames(frames, Params(ds=3), timestamps=np.arange(n) * 0.5,
                           positions=rng.random((n, 2)) if positions else None)


def _crafted(header: object, body: bytes, version: int = 2, raw: bytes | None = None) -> bytes:
    """A file in the version-2 layout (written here independently of the library) with
    ``header`` and a valid checksum, so that only the header's content is wrong."""
    h = raw if raw is not None else json.dumps(header).encode()
    head = MAGIC + struct.pack("<IQ", version, len(h)) + h
    head += b"\0" * (-len(head) % 64)
    data = head + body
    return data + hashlib.sha256(data).digest()


def _good_header_and_body(m: Map) -> tuple[dict, bytes]:
    t = m.templates.tobytes()
    return (
        {"params": m.params.to_dict(), "n": len(m), "d": m.templates.shape[1], "dtype": "uint8",
         "frame_shape": list(m.frame_shape), "timestamps": False, "positions": None},
        t + b"\0" * (-len(t) % 64),
    )


def _rejected(path, **kw) -> str:
    with pytest.raises(ValueError) as e:
        Map.load(path, **kw)
    assert str(path) in str(e.value), e.value
    return str(e.value)


def test_crafted_writer_matches_the_library(tmp_path):
    m = _map(positions=False)
    header, body = _good_header_and_body(m)
    p = tmp_path / "c.map"
    p.write_bytes(_crafted(header, body))
    back = Map.load(p)
    assert np.array_equal(back.templates, m.templates) and back.params == m.params


def test_every_truncation_is_rejected(tmp_path):
    src = tmp_path / "good.map"
    _map().save(src)
    data = src.read_bytes()
    p = tmp_path / "cut.map"
    for k in range(len(data)):
        p.write_bytes(data[:k])
        _rejected(p)
        _rejected(p, mmap=True)


def test_byte_flips_are_all_rejected(tmp_path):
    src = tmp_path / "good.map"
    _map().save(src)
    data = bytearray(src.read_bytes())
    rng = np.random.default_rng(1234)
    p = tmp_path / "flip.map"
    # Every byte of the header region, then seeded random positions over the whole file.
    header_end = data.index(b"}") + 1
    positions = list(range(header_end)) + list(rng.integers(0, len(data), 2000))
    for i in positions:
        bad = bytearray(data)
        bad[i] ^= 1 << int(rng.integers(0, 8))
        p.write_bytes(bytes(bad))
        _rejected(p)
    assert len(positions) >= 2000


@pytest.mark.parametrize("field,value", [
    (f, v)
    for f in ("n", "d", "frame_shape", "dtype", "timestamps", "positions", "params")
    for v in (None, True, "30", 30.9, -1, 0, 2**70, 1e400, float("nan"), [], [[1]], {}, "ab",
              [30, 2.5], [1, 2, 3])
    if (f, v) not in (("positions", None), ("params", {}))  # both valid
] + [
    ("params", {"ds": "10"}), ("params", {"patch_size": 9.5}), ("params", {"window": []}),
    ("params", {"ds": 100000, "vmin": 0.01, "vmax": 100.0, "vstep": 0.01}),  # memory bomb
    ("params", {"ds": 2**64}), ("params", {"vmax": 1e400}), ("params", {"bogus": 1}),
    ("dtype", "V0"), ("dtype", "float64"), ("frame_shape", [8, 15]),
])
def test_crafted_headers_are_rejected(tmp_path, field, value):
    m = _map(positions=False)
    header, body = _good_header_and_body(m)
    header[field] = value
    p = tmp_path / "h.map"
    try:
        p.write_bytes(_crafted(header, body))
    except ValueError:  # json cannot write this value (e.g. nan is fine, but be safe)
        pytest.skip("not representable in JSON")
    _rejected(p)
    _rejected(p, verify=False)


def test_structurally_bad_headers(tmp_path):
    m = _map(positions=False)
    header, body = _good_header_and_body(m)
    p = tmp_path / "h.map"
    cases = [
        _crafted(None, body, raw=b"[" * 100_000 + b"]" * 100_000),  # nested 100k deep
        _crafted(None, body, raw=b"\xff\xfe not json"),
        _crafted([1, 2], body),
        _crafted({**header, "extra": 1}, body),
        _crafted({k: v for k, v in header.items() if k != "n"}, body),
        _crafted(header, body, version=0),
        _crafted(header, body, version=3),
        _crafted(header, body + b"\0" * 64),  # more data than the header says
        MAGIC + struct.pack("<IQ", 2, 2**63) + b"{}",  # header length beyond the file
    ]
    for data in cases:
        p.write_bytes(data)
        _rejected(p)
    p.write_bytes(_crafted(header, body, version=1))
    assert "learn the map again" in _rejected(p)
    p.write_bytes(_crafted(header, body, version=3))
    assert "newer" in _rejected(p)


def test_foreign_files(tmp_path):
    import cv2

    png = tmp_path / "img.map"
    cv2.imwrite(str(tmp_path / "img.png"), np.zeros((4, 4), np.uint8))
    png.write_bytes((tmp_path / "img.png").read_bytes())
    empty = tmp_path / "empty.map"
    empty.write_bytes(b"")
    d = tmp_path / "dir.map"
    d.mkdir()
    for p in (png, empty, d):
        _rejected(p)
    if hasattr(os, "mkfifo"):
        fifo = tmp_path / "fifo.map"
        os.mkfifo(fifo)
        _rejected(fifo)  # returns at once: a FIFO is never opened for reading data
    if sys.platform != "win32":
        loop = tmp_path / "loop.map"
        os.symlink(loop, loop)
        _rejected(loop)
    with pytest.raises(ValueError):
        Map.load("")
    with pytest.raises(FileNotFoundError):
        Map.load(tmp_path / "missing.map")


def test_positions_without_columns_round_trip(tmp_path):
    m = _map(positions=False)
    m2 = Map(m.templates, m.params, m.frame_shape, positions=np.zeros((len(m), 0)))
    p = m2.save(tmp_path / "p.map")
    back = Map.load(p)
    assert back.positions.shape == (len(m), 0)


def test_in_memory_map_survives_the_file_changing(tmp_path):
    m = _map(n=40, positions=False)
    p = m.save(tmp_path / "m.map")
    loaded = Map.load(p)  # default: read into memory
    before = loaded.templates.copy()
    os.truncate(p, 0)
    assert np.array_equal(loaded.templates, before)
