"""The map file format: writing, and reading with a strict check of every byte.

Layout of format version 2 (all integers little-endian)::

    b"SEQSLAM-MAP\\n"             12 bytes
    version: u32, hlen: u64      12 bytes
    header: hlen bytes of JSON   (schema below), zero-padded to a multiple of 64 bytes
    arrays, each zero-padded to a multiple of 64 bytes:
        templates  [n, d] uint8 or float32, row-major
        timestamps [n] float64         (if "timestamps" is true)
        positions  [n, k] float64      (if "positions" is [n, k])
    SHA-256 of every byte above       32 bytes

Header schema (no other keys): ``params`` (a dict of :class:`~seqslam_rs.params.Params`
fields), ``n`` and ``d`` (integers >= 1), ``dtype`` (``"uint8"`` or ``"float32"``),
``frame_shape`` (``[H, W]`` with ``H * W == d``), ``timestamps`` (bool), ``positions``
(``null`` or ``[n, k]``). Version 1 files (whose checksum left out the header) are refused.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from . import _core
from .files import atomic_write, open_regular
from .params import Params

__all__ = ["FORMAT_VERSION", "MapContents", "write_map", "read_map"]

MAGIC = b"SEQSLAM-MAP\n"
FORMAT_VERSION = 2
_ALIGN = 64
_DIGEST = 32
_FIXED = len(MAGIC) + 12
#: Largest header accepted, bytes (a real one is about 1 KB).
MAX_HEADER = 1 << 20
_MAX_N = 1 << 40
_MAX_D = 1 << 31
#: Most pixels per frame a header may give (the largest d of a patch map).
_MAX_FRAME = _MAX_D
_MAX_K = 1 << 16
_CHUNK = 64 << 20
_KEYS = {"params", "n", "d", "dtype", "frame_shape", "timestamps", "positions"}


@dataclass
class MapContents:
    """What a map file holds: the arrays and the fields of its header."""

    templates: np.ndarray
    params: Params
    frame_shape: tuple[int, int]
    timestamps: np.ndarray | None
    positions: np.ndarray | None


def _pad(n: int) -> int:
    return -n % _ALIGN


def write_map(path: str | os.PathLike, m: MapContents, overwrite: bool = True) -> Path:
    """Writes ``m`` to ``path`` atomically (a temporary file beside it, then renamed; with
    ``overwrite=False`` linked, failing with ``FileExistsError`` if ``path`` exists)."""
    blocks = [np.ascontiguousarray(m.templates)]
    if m.timestamps is not None:
        blocks.append(np.ascontiguousarray(m.timestamps, np.float64))
    if m.positions is not None:
        blocks.append(np.ascontiguousarray(m.positions, np.float64))
    header = {
        "params": m.params.to_dict(),
        "n": int(m.templates.shape[0]),
        "d": int(m.templates.shape[1]),
        "dtype": str(m.templates.dtype),
        "frame_shape": [int(x) for x in m.frame_shape],
        "timestamps": m.timestamps is not None,
        "positions": None if m.positions is None else [int(x) for x in m.positions.shape],
    }
    hbytes = json.dumps(header).encode()
    head = MAGIC + struct.pack("<IQ", FORMAT_VERSION, len(hbytes)) + hbytes
    head += b"\0" * _pad(len(head))

    def write(f: BinaryIO) -> None:
        digest = hashlib.sha256()

        def put(data: bytes | memoryview) -> None:
            digest.update(data)
            f.write(data)

        put(head)
        for b in blocks:
            raw = memoryview(b.reshape(-1).view(np.uint8))
            # In pieces: Ctrl-C is seen between writes, not after a multi-GB one.
            for i in range(0, len(raw), _CHUNK):
                put(raw[i : i + _CHUNK])
            put(b"\0" * _pad(len(raw)))
        f.write(digest.digest())

    return atomic_write(path, write, overwrite)


def read_map(path: str | os.PathLike, mmap: bool = False, verify: bool = True) -> MapContents:
    """Reads a map file; see :meth:`seqslam_rs.online.Map.load` for the arguments.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: anything else that is not a valid, complete version-2 map, naming the file.
    """
    path = Path(path)
    try:
        with open_regular(path, "map file") as f:
            return _read(path, f, mmap, verify)
    except OSError as e:  # e.g. EIO while reading
        if isinstance(e, FileNotFoundError):
            raise
        raise ValueError(f"{path}: cannot read the map file ({e.strerror or e})") from e


def _read(path: Path, f: BinaryIO, mmap: bool, verify: bool) -> MapContents:
    size = os.fstat(f.fileno()).st_size
    fixed = f.read(_FIXED)
    if fixed[: len(MAGIC)] != MAGIC:
        raise ValueError(f"{path}: not a seqslam_rs map file")
    if len(fixed) < _FIXED:
        raise ValueError(f"{path}: truncated map file (header)")
    version, hlen = struct.unpack("<IQ", fixed[len(MAGIC):])
    if version > FORMAT_VERSION:
        raise ValueError(
            f"{path}: map format version {version} is newer than this seqslam_rs reads "
            f"({FORMAT_VERSION}); upgrade seqslam_rs"
        )
    if version == 1:
        raise ValueError(
            f"{path}: map format version 1, whose checksum does not cover the header, is no "
            f"longer read; learn the map again (seqslam-rs learn)"
        )
    if version != FORMAT_VERSION:
        raise ValueError(f"{path}: corrupted map file (format version {version})")
    if hlen > MAX_HEADER or _FIXED + hlen > size:
        raise ValueError(f"{path}: truncated or corrupted map file (header length {hlen})")
    raw = f.read(hlen)
    try:
        header = json.loads(raw)
    except (ValueError, RecursionError) as e:  # UnicodeDecodeError is a ValueError
        raise ValueError(f"{path}: corrupted map header (not JSON: {type(e).__name__})") from None
    fields = _check_header(path, header)
    offset = _FIXED + hlen + _pad(_FIXED + hlen)
    layout = [("templates", fields["dtype"], (fields["n"], fields["d"]))]
    if fields["timestamps"]:
        layout.append(("timestamps", np.dtype(np.float64), (fields["n"],)))
    if fields["positions"] is not None:
        layout.append(("positions", np.dtype(np.float64), fields["positions"]))
    spans = []
    for name, dt, shape in layout:
        nbytes = int(np.prod(shape, dtype=object)) * dt.itemsize
        spans.append((name, dt, shape, offset, nbytes))
        offset += nbytes + _pad(nbytes)
    if size != offset + _DIGEST:
        raise ValueError(
            f"{path}: truncated or corrupted map file ({size} bytes, expected {offset + _DIGEST})"
        )
    arrays: dict[str, np.ndarray] = {}
    if mmap:
        if verify:
            f.seek(offset)
            stored = f.read(_DIGEST)
            f.seek(0)
            _check_digest(path, _file_chunks(f, offset), stored)
        for name, dt, shape, start, nbytes in spans:
            if name == "templates":
                # The descriptor that was verified, not the path again: a file put in its
                # place after the check (learn --overwrite) must not be used unchecked.
                arrays[name] = np.memmap(f, dtype=dt, mode="r", offset=start, shape=shape)
            else:
                f.seek(start)
                arrays[name] = np.frombuffer(f.read(nbytes), dt).reshape(shape)
    else:
        body = np.empty(size, np.uint8)
        f.seek(0)
        view, got = memoryview(body), 0
        while got < size:
            k = f.readinto(view[got : got + _CHUNK])
            if not k:
                raise ValueError(f"{path}: truncated map file (it changed while being read)")
            got += k
        if verify:
            chunks = (view[i : min(i + _CHUNK, offset)] for i in range(0, offset, _CHUNK))
            _check_digest(path, chunks, bytes(view[offset:]))
        for name, dt, shape, start, nbytes in spans:
            arrays[name] = body[start : start + nbytes].view(dt).reshape(shape)
    return MapContents(
        arrays["templates"],
        fields["params"],
        fields["frame_shape"],
        arrays.get("timestamps"),
        arrays.get("positions"),
    )


def _file_chunks(f: BinaryIO, n: int) -> Iterator[bytes]:
    left = n
    while left > 0:
        b = f.read(min(_CHUNK, left))
        if not b:
            return
        left -= len(b)
        yield b


def _check_digest(path: Path, chunks: Any, stored: bytes) -> None:
    digest = hashlib.sha256()
    for c in chunks:
        digest.update(c)
    if digest.digest() != stored:
        raise ValueError(f"{path}: corrupted map file (checksum mismatch)")


def _int_field(path: Path, header: dict, key: str, lo: int, hi: int) -> int:
    v = header[key]
    if type(v) is not int or not lo <= v <= hi:
        raise ValueError(f"{path}: corrupted map header ({key}: expected an integer from {lo} "
                         f"to {hi}, got {v!r:.40})")
    return v


def _check_header(path: Path, header: Any) -> dict[str, Any]:
    """The header's fields, typed, or ValueError naming the file and the field."""
    if not isinstance(header, dict) or set(header) != _KEYS:
        got = sorted(header) if isinstance(header, dict) else type(header).__name__
        raise ValueError(f"{path}: corrupted map header (expected the keys {sorted(_KEYS)}, "
                         f"got {got!s:.200})")
    n = _int_field(path, header, "n", 1, _MAX_N)
    d = _int_field(path, header, "d", 1, _MAX_D)
    if header["dtype"] not in ("uint8", "float32"):
        raise ValueError(f"{path}: corrupted map header (dtype: expected 'uint8' or 'float32', "
                         f"got {header['dtype']!r:.40})")
    fs = header["frame_shape"]
    if (not isinstance(fs, list) or len(fs) != 2 or any(type(x) is not int or x < 1 for x in fs)
            or fs[0] * fs[1] > _MAX_FRAME):
        raise ValueError(f"{path}: corrupted map header (frame_shape: expected [H, W] of at most "
                         f"{_MAX_FRAME} pixels, got {fs!r:.60})")
    if type(header["timestamps"]) is not bool:
        raise ValueError(f"{path}: corrupted map header (timestamps: expected true or false)")
    pos = header["positions"]
    if pos is not None and (not isinstance(pos, list) or len(pos) != 2 or pos[0] != n
                            or type(pos[0]) is not int or type(pos[1]) is not int
                            or not 0 <= pos[1] <= _MAX_K):
        raise ValueError(f"{path}: corrupted map header (positions: expected null or [{n}, k] "
                         f"with 0 <= k <= {_MAX_K}, got {pos!r:.60})")
    if not isinstance(header["params"], dict):
        raise ValueError(f"{path}: corrupted map header (params: expected an object)")
    try:
        params = Params.from_dict(header["params"])
    except (ValueError, TypeError) as e:
        raise ValueError(f"{path}: corrupted map header (params: {e})") from None
    try:
        want = _core.template_length(params.compiled, fs[0], fs[1])
    except ValueError as e:
        raise ValueError(f"{path}: corrupted map header (frame_shape: {e})") from None
    if want != d:
        raise ValueError(f"{path}: corrupted map header (frame_shape: frames of {fs!r:.60} give "
                         f"templates of {want} values under the map's front end, not d = {d})")
    return {
        "params": params,
        "n": n,
        "d": d,
        "dtype": np.dtype(header["dtype"]),
        "frame_shape": (fs[0], fs[1]),
        "timestamps": header["timestamps"],
        "positions": None if pos is None else (pos[0], pos[1]),
    }
