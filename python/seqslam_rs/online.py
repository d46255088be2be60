"""Online localisation: a streaming :class:`Localizer` and learned :class:`Map` files.

Each incoming frame becomes a template, is compared with every template of the map (one
SAD row, SIMD), its difference vector is neighbourhood-normalised, and the ``ds`` most
recent vectors are searched for a coherent sequence (the paper's trailing window). Work
per frame is O(map size); nothing is recomputed. A query traverse streamed through
``mode="localise"`` gives exactly the matches of batch :func:`seqslam_rs.match` with
``window="trailing"`` and the same parameters.

Indices: ``Match.query`` counts frames of the stream from 0; ``Match.reference_index`` is a
0-based template index of the map.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

from . import _core
from .params import Params, resolve_simd, resolve_threads
from .result import atomic_write

__all__ = ["Map", "Localizer", "Match", "MAP_FORMAT_VERSION"]

_MAGIC = b"SEQSLAM-MAP\n"
MAP_FORMAT_VERSION = 1
_ALIGN = 64
# Fields that shape the templates: a map only serves parameters that agree on them.
_TEMPLATE_FIELDS = ("patch_size", "patch_mode", "template_dtype")


@dataclass(frozen=True)
class Match:
    """The match of one streamed frame.

    Attributes:
        query: index of the frame in the stream (0-based).
        reference_index: map template reached at this frame (0-based), -1 if none fits.
        velocity: speed ratio of the best trajectory (map frames per stream frame).
        score: mean normalised difference along it (lower = better).
        ratio: uniqueness ratio in [0, 1] (lower = more unique).
        matched: accepted by the parameters' criterion.
    """

    query: int
    reference_index: int
    velocity: float
    score: float
    ratio: float
    matched: bool


@dataclass
class Map:
    """Templates learned from one traverse, with the parameters that made them.

    Attributes:
        templates: ``[N, D]`` uint8 or float32 templates (row-major flatten of each frame).
        params: the parameters (the template fields must match any Localizer using it).
        frame_shape: ``(H, W)`` of the frames the templates came from.
        timestamps: float64 ``[N]`` seconds, or ``None``.
        positions: float64 ``[N, K]`` (e.g. x, y in metres), or ``None``.
    """

    templates: np.ndarray
    params: Params
    frame_shape: tuple[int, int]
    timestamps: np.ndarray | None = None
    positions: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = self.templates
        if not isinstance(t, np.ndarray) or t.ndim != 2 or t.dtype not in (np.uint8, np.float32):
            raise ValueError("templates: expected a 2-D uint8 or float32 array [N, D]")
        h, w = self.frame_shape
        if t.shape[1] != h * w:
            raise ValueError(f"templates: expected {h * w} values per template for frames {h}x{w}")
        if t.dtype == np.float32 and not np.isfinite(t).all():
            raise ValueError("templates: expected finite values")
        if str(t.dtype) != self.params.template_dtype:
            raise ValueError(
                f"templates: dtype {t.dtype} does not match params.template_dtype "
                f"{self.params.template_dtype!r}"
            )
        for name in ("timestamps", "positions"):
            a = getattr(self, name)
            if a is not None and len(a) != len(t):
                raise ValueError(f"{name}: expected {len(t)} entries, one per template, got {len(a)}")

    def __len__(self) -> int:
        return int(self.templates.shape[0])

    @classmethod
    def from_frames(
        cls,
        frames: np.ndarray,
        params: Params | None = None,
        timestamps: np.ndarray | None = None,
        positions: np.ndarray | None = None,
    ) -> Map:
        """Learns a map from grey uint8 frames ``[N, H, W]``."""
        p = params or Params()
        frames = np.asarray(frames)
        if frames.ndim != 3 or frames.dtype != np.uint8 or frames.shape[0] == 0:
            raise ValueError(f"frames: expected non-empty uint8 [N, H, W], got {frames.dtype} {frames.shape}")
        t = _core.patch_normalise(frames, p.patch_size, p.patch_mode, p.template_dtype,
                                  resolve_threads(p.n_threads))
        return cls(t, p, (int(frames.shape[1]), int(frames.shape[2])),
                   None if timestamps is None else np.asarray(timestamps, np.float64),
                   None if positions is None else np.asarray(positions, np.float64))

    def save(self, path: str | os.PathLike) -> Path:
        """Writes the map atomically (temporary file renamed): a header with the format
        version, parameters, shapes and a SHA-256 checksum, then the raw arrays."""
        path = Path(path)
        blocks = [np.ascontiguousarray(self.templates)]
        if self.timestamps is not None:
            blocks.append(np.ascontiguousarray(self.timestamps, np.float64))
        if self.positions is not None:
            blocks.append(np.ascontiguousarray(self.positions, np.float64))
        digest = hashlib.sha256()
        for b in blocks:
            digest.update(memoryview(b).cast("B"))
        header = {
            "params": self.params.to_dict(),
            "n": len(self),
            "d": int(self.templates.shape[1]),
            "dtype": str(self.templates.dtype),
            "frame_shape": list(self.frame_shape),
            "timestamps": self.timestamps is not None,
            "positions": None if self.positions is None else list(self.positions.shape),
            "sha256": digest.hexdigest(),
        }
        hbytes = json.dumps(header).encode()
        head = _MAGIC + struct.pack("<IQ", MAP_FORMAT_VERSION, len(hbytes)) + hbytes
        head += b"\0" * (-len(head) % _ALIGN)

        def write(f: BinaryIO) -> None:
            f.write(head)
            for b in blocks:
                f.write(memoryview(b).cast("B"))

        return atomic_write(path, write)

    @classmethod
    def load(cls, path: str | os.PathLike, mmap: bool = True, verify: bool = True) -> Map:
        """Reads a map. ``mmap=True`` memory-maps the templates (large maps load at once);
        ``verify`` checks the checksum. A truncated, corrupted, foreign or newer-version
        file raises ``ValueError`` naming the file."""
        path = Path(path)
        size = path.stat().st_size
        with open(path, "rb") as f:
            magic = f.read(len(_MAGIC))
            if magic != _MAGIC:
                raise ValueError(f"{path}: not a seqslam_rs map file")
            fixed = f.read(12)
            if len(fixed) < 12:
                raise ValueError(f"{path}: truncated map file (header)")
            version, hlen = struct.unpack("<IQ", fixed)
            if version > MAP_FORMAT_VERSION:
                raise ValueError(
                    f"{path}: map format version {version} is newer than this seqslam_rs reads "
                    f"({MAP_FORMAT_VERSION}); upgrade seqslam_rs"
                )
            if hlen > size:
                raise ValueError(f"{path}: truncated or corrupted map file (header length)")
            try:
                header = json.loads(f.read(hlen))
                params = Params.from_dict(header["params"])
                n, d, dtype = int(header["n"]), int(header["d"]), np.dtype(header["dtype"])
                frame_shape = (int(header["frame_shape"][0]), int(header["frame_shape"][1]))
            except (ValueError, KeyError, TypeError, IndexError) as e:
                raise ValueError(f"{path}: corrupted map header ({e})") from e
        offset = len(_MAGIC) + 12 + hlen
        offset += -offset % _ALIGN
        layout = [("templates", dtype, (n, d))]
        if header.get("timestamps"):
            layout.append(("timestamps", np.dtype(np.float64), (n,)))
        if header.get("positions"):
            layout.append(("positions", np.dtype(np.float64), tuple(header["positions"])))
        need = offset + sum(int(np.prod(s)) * t.itemsize for _, t, s in layout)
        if size != need:
            raise ValueError(f"{path}: truncated or corrupted map file ({size} bytes, expected {need})")
        arrays: dict[str, np.ndarray] = {}
        digest = hashlib.sha256()
        for name, dt, shape in layout:
            if mmap and name == "templates":
                a = np.memmap(path, dtype=dt, mode="r", offset=offset, shape=shape)
            else:
                a = np.fromfile(path, dtype=dt, count=int(np.prod(shape)), offset=offset).reshape(shape)
            if verify:
                flat = a.reshape(-1)
                step = max(1, (64 << 20) // dt.itemsize)
                for i in range(0, flat.size, step):
                    digest.update(memoryview(np.ascontiguousarray(flat[i : i + step])).cast("B"))
            arrays[name] = a
            offset += int(np.prod(shape)) * dt.itemsize
        if verify and digest.hexdigest() != header.get("sha256"):
            raise ValueError(f"{path}: corrupted map file (checksum mismatch)")
        try:
            return cls(arrays["templates"], params, frame_shape, arrays.get("timestamps"),
                       arrays.get("positions"))
        except ValueError as e:
            raise ValueError(f"{path}: inconsistent map file ({e})") from e


class Localizer:
    """Streaming SeqSLAM localiser.

    Args:
        params: parameters (default: the map's, else the ``paper`` preset). Must use
            ``window="trailing"`` and ``enhance="paper"`` (the causal combination).
        map: a :class:`Map` to localise against (``mode="localise"``).
        mode: ``"localise"`` (default with a map; the stream never extends the map) or
            ``"slam"`` (default without one; every frame is learned and matched against
            earlier ones except the ``r_recent`` newest: loop closure within one drive).
        r_recent: templates excluded in slam mode (default ``2 * ds``).
        hint_tolerance: with an odometry hint, velocities within this relative distance of
            the hinted one are searched (at least the nearest one).

    A Localizer is not shared between threads; use one per thread (they do not interfere).
    """

    def __init__(
        self,
        params: Params | None = None,
        map: Map | None = None,
        mode: str | None = None,
        r_recent: int | None = None,
        hint_tolerance: float = 0.1,
    ) -> None:
        mode = mode or ("localise" if map is not None else "slam")
        if mode not in ("localise", "slam"):
            raise ValueError(f"mode: expected 'localise' or 'slam', got {mode!r}")
        if mode == "localise":
            if map is None:
                raise ValueError("map: expected a Map in localise mode")
            if len(map) == 0:
                raise ValueError("map: expected a non-empty map in localise mode")
        p = params or (map.params if map is not None else Params())
        if map is not None:
            for f in _TEMPLATE_FIELDS:
                if getattr(p, f) != getattr(map.params, f):
                    raise ValueError(
                        f"params: {f} = {getattr(p, f)!r} is incompatible with the map's "
                        f"{getattr(map.params, f)!r}"
                    )
        if p.window != "trailing":
            raise ValueError("window: expected 'trailing' for online localisation")
        if p.enhance != "paper":
            raise ValueError("enhance: expected 'paper' for online localisation")
        if r_recent is None:
            r_recent = 2 * p.ds
        if isinstance(r_recent, bool) or not isinstance(r_recent, int) or r_recent < 0:
            raise ValueError(f"r_recent: expected an integer >= 0, got {r_recent!r}")
        if not (hint_tolerance >= 0):
            raise ValueError(f"hint_tolerance: expected a number >= 0, got {hint_tolerance!r}")
        self.params, self.mode, self.r_recent = p, mode, r_recent
        self._map = map
        self._frame_shape = map.frame_shape if map is not None else None
        self._velocities = np.asarray(_core.trajectories(p.to_core())["velocities"])
        self._hint_tol = hint_tolerance
        self._state: _core.OnlineState | None = None
        self._simd, self._threads = resolve_simd(p.simd), resolve_threads(p.n_threads)
        self._count = 0

    def _template(self, frame: np.ndarray) -> np.ndarray:
        frame = np.asarray(frame)
        p = self.params
        if frame.ndim == 1:
            if self._frame_shape is None:
                raise ValueError("frame: the first frame of a slam stream must be an image [H, W]")
            d = self._frame_shape[0] * self._frame_shape[1]
            if frame.shape[0] != d or str(frame.dtype) != p.template_dtype:
                raise ValueError(
                    f"frame: expected a {p.template_dtype} template of {d} values, got "
                    f"{frame.dtype} with {frame.shape[0]}"
                )
            return frame
        if frame.ndim != 2 or frame.dtype != np.uint8:
            raise ValueError(
                f"frame: expected a grey uint8 image [H, W] or a template, got {frame.dtype} "
                f"with shape {frame.shape}"
            )
        if self._frame_shape is None:
            self._frame_shape = (int(frame.shape[0]), int(frame.shape[1]))
        if tuple(frame.shape) != self._frame_shape:
            raise ValueError(
                f"frame: expected {self._frame_shape[0]}x{self._frame_shape[1]} (H x W) like the "
                f"map, got {frame.shape[0]}x{frame.shape[1]}"
            )
        return _core.patch_normalise(frame[None], p.patch_size, p.patch_mode, p.template_dtype, 1)[0]

    def _allowed(self, velocity_hint: float | None) -> list[bool] | None:
        if velocity_hint is None:
            return None
        if not (velocity_hint > 0 and np.isfinite(velocity_hint)):
            raise ValueError(f"velocity_hint: expected a finite number > 0, got {velocity_hint!r}")
        v = self._velocities
        mask = np.abs(v - velocity_hint) <= self._hint_tol * velocity_hint
        mask[np.argmin(np.abs(v - velocity_hint))] = True
        return mask.tolist()

    def step(self, frame: np.ndarray, velocity_hint: float | None = None) -> Match | None:
        """Processes one frame: a grey uint8 image ``[H, W]`` of the map's size, or a
        template ``[D]``. ``velocity_hint`` (odometry: map frames travelled per stream frame)
        narrows the velocities searched. Returns ``None`` until ``ds`` frames have been seen."""
        t = self._template(frame)
        if self._state is None:
            d = self._frame_shape[0] * self._frame_shape[1]
            self._state = _core.OnlineState(self.params.to_core(), d, self.mode, self.r_recent)
        map_t = self._map.templates if self.mode == "localise" else None
        out = self._state.step(map_t, t, self._allowed(velocity_hint), self._simd, self._threads)
        q = self._count
        self._count += 1
        if out is None:
            return None
        return Match(q, int(out[0]), float(out[1]), float(out[2]), float(out[3]), bool(out[4]))

    def extend(
        self, frames: Iterable[np.ndarray], velocity_hints: Iterable[float] | None = None
    ) -> list[Match | None]:
        """Processes many frames in order; one entry per frame."""
        hints = iter(velocity_hints) if velocity_hints is not None else None
        return [self.step(f, next(hints) if hints is not None else None) for f in frames]

    @property
    def map(self) -> Map | None:
        """The map: the given one, or in slam mode the templates learned so far."""
        if self.mode == "localise":
            return self._map
        if self._state is None or self._frame_shape is None:
            return None
        return Map(self._state.learned(), self.params, self._frame_shape)
