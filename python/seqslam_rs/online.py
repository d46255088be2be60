"""Online localisation: a streaming :class:`Localizer` and learned :class:`Map` files.

Each incoming frame becomes a template, is compared with every template of the map (one
SAD row, SIMD), its difference vector is neighbourhood-normalised, and the ``ds`` most
recent vectors are searched for a coherent sequence (the paper's trailing window). Work
per frame is O(map size); nothing is recomputed. A query traverse streamed through
``mode="localise"`` gives exactly the matches of batch :func:`seqslam_rs.match` with
``window="trailing"`` and the same parameters. With ``tracking=True`` a frame after a
confident match searches only near where the stream can be now (O(window), see
:class:`Localizer`).

Loop closure within one drive (``mode="slam"``, the ``seqslam-rs loops`` command): every
frame is also learned, and :func:`closure_eligible` with :data:`LOOP_PARAMS` is the
acceptance rule chosen on traverses it was not tuned on (docs/results/loops.md).

Indices: ``Match.query`` counts frames of the stream from 0; ``Match.reference_index`` is a
0-based template index of the map (in slam mode, the index of an earlier frame).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import _core
from .errors import OutOfMemory
from .mapfile import FORMAT_VERSION as MAP_FORMAT_VERSION
from .mapfile import MapContents, read_map, write_map
from .matching import make_templates
from .memory import available_memory, format_size
from .params import Params, check_int, resolve_simd, resolve_threads
from .result import MatchResult

__all__ = ["Map", "Localizer", "Match", "MAP_FORMAT_VERSION", "check_online", "stream_result",
           "TRACK_MARGIN", "FULL_EVERY", "closure_eligible", "LOOP_PARAMS", "LOOP_EXCLUDE_DS",
           "LOOP_EDGE_DS"]

#: Largest magnitude of a float32 map template value (the core's limit for templates and
#: descriptors): differences stay far inside float32 (z-scores are below P, HOG below 1).
MAX_FLOAT_TEMPLATE: float = _core.MAX_VALUE


def _front_text(front: dict) -> str:
    """A front end (``Params.front_end()``) as ``features='hog', hog_cell=8, ...``: a map
    only serves parameters whose front end is its own."""
    return ", ".join(f"{k}={v!r}" for k, v in front.items())

#: Default ``track_margin`` of a tracking Localizer: map templates on each side of the window.
TRACK_MARGIN = 20
#: Default ``full_every``: most tracked frames between two full searches.
FULL_EVERY = 100


#: What the offline-only ``robust`` preset changes to run online: no normalisation across
#: queries, and shifts chosen per cell with the cost and the z threshold the protocol chose
#: for that rule before ``shift_rule="traverse"`` (docs/results/presets.md, issue 26).
_ONLINE_CHANGES: dict[str, Any] = {"q_window": 0, "shift_rule": "cell", "shift_penalty": 0.05,
                                   "threshold": -3.61}
#: The ``robust`` preset as it runs online (:data:`_ONLINE_CHANGES`).
ROBUST_ONLINE: Params = Params.preset("robust", **_ONLINE_CHANGES)
_ROBUST_ONLINE_TEXT = ("Params.preset('robust', "
                       + ", ".join(f"{k}={v!r}" for k, v in _ONLINE_CHANGES.items()) + ")")


def check_online(params: Params) -> None:
    """Raises ``ValueError`` unless ``params`` can run online: the causal combination
    ``window="trailing"`` with ``enhance="paper"`` and no normalisation across queries (a
    map learned for other parameters could never be localised against). ``ds_min`` runs
    online as offline: the first frames of a stream are matched along the shorter
    sequences they have."""
    if params.q_window:
        raise ValueError(
            f"q_window: expected 0 for online localisation, got {params.q_window}: its window "
            f"reaches {params.q_window // 2} frames after each query, which have not arrived "
            f"when the query is matched (the robust preset online: {_ROBUST_ONLINE_TEXT})"
        )
    if params.shift_rule != "cell" and params.max_shift > 0:
        raise ValueError(
            f"shift_rule: expected 'cell' for online localisation, got {params.shift_rule!r}: one "
            f"shift for the whole traverse needs the whole query traverse, which has not arrived "
            f"(the robust preset online: {_ROBUST_ONLINE_TEXT})"
        )
    if params.window != "trailing":
        raise ValueError(f"window: expected 'trailing' for online localisation, got {params.window!r}")
    if params.enhance != "paper":
        raise ValueError(f"enhance: expected 'paper' for online localisation, got {params.enhance!r}")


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
        shift: with ``max_shift > 0``, the lateral shift in pixels whose overlap gave the
            matched cell (query column ``x`` against map column ``x + shift``;
            docs/algorithm.md, section 2c); ``None`` without shifts or without a match.
    """

    query: int
    reference_index: int
    velocity: float
    score: float
    ratio: float
    matched: bool
    shift: int | None = None


def stream_result(matches: Sequence[Match | None], params: Params, n_reference: int) -> MatchResult:
    """The matches of a stream (one entry per frame, ``None`` before a full sequence) as a
    :class:`~seqslam_rs.result.MatchResult` without matrices, for evaluation and pages."""
    rows = [(-1, np.nan, np.nan, np.nan, False) if m is None else
            (m.reference_index, m.velocity, m.score, m.ratio, m.matched) for m in matches]
    cols = list(zip(*rows)) if rows else [()] * 5
    shift = None
    if params.max_shift > 0:
        shift = np.asarray([0 if m is None or m.shift is None else m.shift for m in matches], np.int32)
    return MatchResult(
        reference_index=np.asarray(cols[0], np.int64), velocity=np.asarray(cols[1], np.float32),
        score=np.asarray(cols[2], np.float32), ratio=np.asarray(cols[3], np.float32),
        matched=np.asarray(cols[4], bool), params=params, n_reference=n_reference, shift=shift)


#: Loop closure in slam mode, the defaults of ``seqslam-rs loops``: the acceptance rule chosen
#: by the leave-one-traverse-out protocol of docs/results/loops.md
#: (``python docs/results/loops.py``, which checks these constants against its choice). The
#: paper preset as it is floods a slam stream with false closures (its score threshold was
#: calibrated for two traverses, and the best anchor of a frame with no revisit is often the
#: edge of the search, next to the excluded recent frames): the rule searches as the
#: ``robust`` preset does online (patch + HOG templates, ds 20, ds_min 10), excludes
#: ``LOOP_EXCLUDE_DS * ds`` recent frames, accepts a closure when its uniqueness ratio is at
#: most the threshold, and only where :func:`closure_eligible` allows with an edge margin of
#: ``LOOP_EDGE_DS * ds``. Without lateral shifts (``max_shift=0``): the rule was chosen so.
LOOP_PARAMS: Params = Params.preset("robust", q_window=0, max_shift=0, shift_penalty=0.0,
                                    shift_rule="cell", criterion="ratio", threshold=0.76)
#: Recent frames the loop search excludes (``Localizer(r_recent=...)``), in sequence lengths.
LOOP_EXCLUDE_DS: int = 4
#: Newest searchable frames a closure may not land on (:func:`closure_eligible`), in ds.
LOOP_EDGE_DS: int = 1


def closure_eligible(result: MatchResult, r_recent: int, edge_margin: int) -> np.ndarray:
    """bool ``[N]``: the frames of a slam stream (``result``, one entry per frame, e.g.
    :func:`stream_result`) whose closure an acceptance threshold may accept.

    Frame ``j`` is eligible when it has a sequence (``reference_index[j] >= 0``), a
    second-best anchor exists (``ratio[j] > 0``; the ratio is 0 when no anchor lies outside
    the best's ``r_exclude`` window, so uniqueness cannot be judged, e.g. while the map is
    short), and the earlier frame ``i = reference_index[j]`` is not among the
    ``edge_margin`` newest searchable frames: ``j - i > r_recent + edge_margin`` (a slam
    search sees frames ``i < j - r_recent``). Near that edge the difference to the frame
    falls steadily towards the excluded recent frames of the same drive, so the best anchor
    there is the edge of the search rather than a revisit (docs/results/loops.md).
    """
    r_recent = check_int("r_recent", r_recent, 0)
    edge_margin = check_int("edge_margin", edge_margin, 0)
    idx = np.asarray(result.reference_index)
    with np.errstate(invalid="ignore"):
        second = np.asarray(result.ratio) > 0  # NaN (no sequence) compares False
    gap = np.arange(len(idx)) - idx
    return (idx >= 0) & second & (gap > r_recent + edge_margin)


@dataclass
class Map:
    """Templates learned from one traverse, with the parameters that made them.

    Attributes:
        templates: ``[N, D]`` uint8 or float32 templates as :func:`~seqslam_rs.make_templates`
            makes them (a patch template is the row-major flatten of its frame; with
            ``params.max_shift > 0`` every template is column-major over its grid,
            docs/algorithm.md section 2c).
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
        if t.shape[0] == 0:
            raise ValueError("templates: expected at least one template")
        if not isinstance(self.params, Params):
            raise TypeError(f"params: expected a Params, got {type(self.params).__name__}")
        fs = self.frame_shape
        if (not isinstance(fs, (tuple, list)) or len(fs) != 2
                or any(isinstance(x, bool) or not isinstance(x, (int, np.integer)) or x < 1
                       for x in fs)):
            raise ValueError(f"frame_shape: expected (H, W) of positive integers, got {fs!r}")
        self.frame_shape = (int(fs[0]), int(fs[1]))
        h, w = self.frame_shape
        d = _core.template_length(self.params.compiled, h, w)
        if t.shape[1] != d:
            raise ValueError(f"templates: expected {d} values per template for frames {h}x{w} "
                             f"({_front_text(self.params.front_end())})")
        if t.dtype == np.float32 and not (np.abs(t) <= MAX_FLOAT_TEMPLATE).all():
            # NaN, inf, or a value whose differences overflow float32 (3e38 blanked the
            # next ds matches).
            raise ValueError(f"templates: expected finite values of magnitude at most "
                             f"{MAX_FLOAT_TEMPLATE:g}")
        if str(t.dtype) != self.params.template_dtype:
            raise ValueError(
                f"templates: dtype {t.dtype} does not match params.template_dtype "
                f"{self.params.template_dtype!r}"
            )
        for name, ndim in (("timestamps", 1), ("positions", 2)):
            a = getattr(self, name)
            if a is None:
                continue
            a = np.asarray(a, np.float64)
            if a.ndim != ndim or len(a) != len(t):
                shape = f"[{len(t)}]" if ndim == 1 else f"[{len(t)}, K]"
                raise ValueError(f"{name}: expected a float array {shape}, one entry per "
                                 f"template, got shape {a.shape}")
            setattr(self, name, a)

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
        """Learns a map from grey uint8 frames ``[N, H, W]`` (an array, or a
        :class:`~seqslam_rs.io.Traverse` such as ``io.load_folder(...)`` returns, whose
        timestamps are then used unless ``timestamps`` is given)."""
        p = params or Params()
        if timestamps is None:
            timestamps = getattr(frames, "timestamps", None)
        frames = np.asarray(getattr(frames, "frames", frames))
        if frames.ndim != 3 or frames.dtype != np.uint8 or frames.shape[0] == 0:
            raise ValueError(f"frames: expected non-empty uint8 [N, H, W], got {frames.dtype} {frames.shape}")
        p = p.at_frame_size(int(frames.shape[1]), int(frames.shape[2]))
        t = make_templates(frames, p)
        return cls(t, p, (int(frames.shape[1]), int(frames.shape[2])),
                   None if timestamps is None else np.asarray(timestamps, np.float64),
                   None if positions is None else np.asarray(positions, np.float64))

    def save(self, path: str | os.PathLike, overwrite: bool = True) -> Path:
        """Writes the map atomically (temporary file renamed) in the format of
        :mod:`seqslam_rs.mapfile`: a header, the arrays and a SHA-256 of every byte.
        ``overwrite=False``: ``FileExistsError`` if ``path`` exists when the file is
        committed (checked atomically, so two writers cannot both succeed)."""
        return write_map(path, MapContents(self.templates, self.params, self.frame_shape,
                                           self.timestamps, self.positions), overwrite)

    @classmethod
    def load(cls, path: str | os.PathLike, mmap: bool = False, verify: bool = True) -> Map:
        """Reads a map written by :meth:`save`.

        Args:
            path: the map file (a regular file).
            mmap: ``False`` (default) reads the file into memory, so that nothing done to the
                file later can affect the map. ``True`` memory-maps the templates (a large
                map opens at once and its pages are shared between processes); the file must
                then stay unchanged while the map is in use: truncating or rewriting it under
                a running Localizer crashes the process (SIGBUS) or changes its templates.
            verify: check the SHA-256 checksum, which covers every byte of the file (header,
                parameters, arrays); reads the whole file once.

        Raises:
            FileNotFoundError: ``path`` does not exist.
            ValueError: anything else that is not a valid, complete map of the format this
                seqslam_rs reads (a directory, FIFO or device; a truncated, corrupted, foreign
                or older-format file; a header outside the schema); the message names the file.
        """
        c = read_map(path, mmap=mmap, verify=verify)
        try:
            return cls(c.templates, c.params, c.frame_shape, c.timestamps, c.positions)
        except ValueError as e:
            raise ValueError(f"{Path(path)}: inconsistent map file ({e})") from e


class Localizer:
    """Streaming SeqSLAM localiser.

    ``Localizer(my_map)`` localises against a map; every other argument is keyword-only.

    Args:
        map: a :class:`Map` to localise against (``mode="localise"``), or ``None``.
        params: parameters (default: the map's, else the ``paper`` preset). Must use
            ``window="trailing"`` and ``enhance="paper"`` (the causal combination).
        mode: ``"localise"`` (default with a map; the stream never extends the map) or
            ``"slam"`` (default without one; every frame is learned and matched against
            earlier ones except the ``r_recent`` newest: loop closure within one drive).
            A slam match's ``matched`` is the parameters' criterion alone, which with the
            paper preset accepts far too many closures; the loop-closure rule is
            :data:`LOOP_PARAMS` with ``r_recent = LOOP_EXCLUDE_DS * ds`` and
            :func:`closure_eligible` (what ``seqslam-rs loops`` runs).
        r_recent: templates excluded in slam mode (default ``2 * ds``): frame ``j`` is
            matched against frames ``i < j - r_recent``.
        hint_tolerance: with an odometry hint, velocities within this relative distance of
            the hinted one are searched (at least the nearest one).
        tracking: after a confident (accepted) match, search only the map templates the
            velocities allow since then, plus ``track_margin`` on each side; the work of a
            tracked step does not grow with the map. A full search runs when there is no
            confident match to start from, every ``full_every`` frames, and whenever the
            tracked match is rejected by the criterion or lies on the edge of its window.
            Cells are computed exactly; what is approximate is where the search looks (a
            better match outside the window is missed until the next full search) and the
            ratio, whose second best is taken within the window (docs/algorithm.md, section 9).
        track_margin: map templates added on each side of the tracked window (>= 0).
        full_every: at most this many tracked frames between two full searches (>= 1).

    A Localizer is not shared between threads; use one per thread (they do not interfere).
    """

    def __init__(
        self,
        map: Map | None = None,
        *,
        params: Params | None = None,
        mode: str | None = None,
        r_recent: int | None = None,
        hint_tolerance: float = 0.1,
        tracking: bool = False,
        track_margin: int = TRACK_MARGIN,
        full_every: int = FULL_EVERY,
    ) -> None:
        if isinstance(map, Params):
            raise TypeError("map: expected a Map, got Params (the first argument is the map; "
                            "pass parameters as params=...)")
        if map is not None and not isinstance(map, Map):
            raise TypeError(f"map: expected a Map (Map.load(path) reads a file), got "
                            f"{type(map).__name__}")
        if params is not None and not isinstance(params, Params):
            raise TypeError(f"params: expected a Params, got {type(params).__name__}")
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
            p = p.at_frame_size(*map.frame_shape)
            if p.front_end() != map.params.front_end():
                raise ValueError(
                    f"params: the front end ({_front_text(p.front_end())}) is incompatible "
                    f"with the map's ({_front_text(map.params.front_end())}); templates of one "
                    "front end cannot be matched against another's"
                )
        check_online(p)
        r_recent = check_int("r_recent", 2 * p.ds if r_recent is None else r_recent, 0)
        if not (isinstance(hint_tolerance, (int, float, np.floating, np.integer))
                and not isinstance(hint_tolerance, bool) and 0 <= hint_tolerance < float("inf")):
            raise ValueError(f"hint_tolerance: expected a finite number >= 0, got {hint_tolerance!r}")
        if not isinstance(tracking, bool):
            raise ValueError(f"tracking: expected True or False, got {tracking!r}")
        margin = check_int("track_margin", track_margin, 0)
        every = check_int("full_every", full_every, 1)
        self._tracking = (margin, every) if tracking else None
        self.params, self.mode, self.r_recent = p, mode, r_recent
        self._map = map
        self._frame_shape = map.frame_shape if map is not None else None
        traj = _core.trajectories(p.compiled)
        self._velocities = np.asarray(traj["velocities"])
        self._hint_tol = hint_tolerance
        # One state per front end matched on its own (two for features="patch+hog"), each
        # with the map columns it owns (copied once when they are not the whole template).
        self._parts = p.parts()
        self._states: list[_core.OnlineState] = []
        self._map_parts: list[np.ndarray] | None = None
        self._last_part = 0
        self._simd, self._threads = resolve_simd(p.simd), resolve_threads(p.n_threads)
        self._count = 0
        self._busy = threading.Lock()
        # The ring of the L newest difference rows holds L float32 rows of the map's size:
        # a map (or, in slam mode, a stream) larger than memory allows is refused up front.
        n_rows = len(traj["query_offsets"])
        self._max_refs = max(1, available_memory() // (2 * 4 * n_rows))
        if map is not None and len(map) > self._max_refs:
            raise OutOfMemory(
                f"ds: the {n_rows} newest difference rows of a {len(map)}-template map need "
                f"{format_size(4 * n_rows * len(map))}, more than the available memory allows; use a "
                f"shorter ds or a smaller map"
            )

    def _template(self, frame: np.ndarray) -> np.ndarray:
        frame = np.asarray(frame)
        p = self.params
        if frame.ndim == 1:
            if self._frame_shape is None:
                raise ValueError("frame: the first frame of a slam stream must be an image [H, W]")
            d = _core.template_length(p.compiled, *self._frame_shape)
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
            # The first frame of a slam stream sets the frame size (and patch+hog's templates).
            self.params = p = p.at_frame_size(*self._frame_shape)
            self._parts = p.parts()
        if tuple(frame.shape) != self._frame_shape:
            raise ValueError(
                f"frame: expected {self._frame_shape[0]}x{self._frame_shape[1]} (H x W) like the "
                f"map, got {frame.shape[0]}x{frame.shape[1]}"
            )
        return _core.templates(frame[None], p.compiled, self._simd, 1)[0]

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
        narrows the velocities searched. Returns ``None`` until ``ds`` frames (``ds_min``
        when it is set) have been seen.

        Raises ``RuntimeError`` if another thread is in ``step`` of the same Localizer (a
        stream is sequential: use one Localizer per thread, or a lock around it)."""
        if not self._busy.acquire(blocking=False):
            raise RuntimeError(
                "Localizer.step: this Localizer is in use by another thread; a stream is "
                "sequential, so use one Localizer per thread (or guard it with a lock)"
            )
        try:
            return self._step(frame, velocity_hint)
        finally:
            self._busy.release()

    def _step(self, frame: np.ndarray, velocity_hint: float | None) -> Match | None:
        t = self._template(frame)
        if self.mode == "slam" and self._count >= self._max_refs:
            raise OutOfMemory(
                f"Localizer: {self._count} templates learned; the difference rows of ds frames "
                f"against more would not fit in the available memory (use a shorter ds)")
        if not self._states:
            for part, _ in self._parts:
                d = _core.template_length(part.compiled, *self._frame_shape)
                self._states.append(_core.OnlineState(part.compiled, d, self.mode, self.r_recent,
                                                      self._tracking))
        if self.mode == "localise" and self._map_parts is None:
            whole = self._map.templates
            self._map_parts = [whole if cols == slice(None) else np.ascontiguousarray(whole[:, cols])
                               for _, cols in self._parts]
        allowed = self._allowed(velocity_hint)
        outs = [
            state.step(None if self._map_parts is None else self._map_parts[k],
                       np.ascontiguousarray(t[cols]), allowed, self._simd, self._threads)
            for k, (state, (_, cols)) in enumerate(zip(self._states, self._parts))
        ]
        out = outs[0] if len(outs) == 1 else _core.lower_step(outs[0], outs[1])
        self._last_part = 1 if len(outs) > 1 and out is not None and out == outs[1] != outs[0] else 0
        q = self._count
        self._count += 1
        if out is None:
            return None
        shift = None
        if self.params.max_shift > 0 and out[0] >= 0:
            k = self._last_part
            shift = self._states[k].shift(None if self._map_parts is None else self._map_parts[k],
                                          int(out[0]), self._simd)
        return Match(q, int(out[0]), float(out[1]), float(out[2]), float(out[3]), bool(out[4]), shift)

    def extend(
        self, frames: Iterable[np.ndarray], velocity_hints: Iterable[float] | None = None
    ) -> list[Match | None]:
        """Processes many frames in order; one entry per frame."""
        frames = list(frames)
        if velocity_hints is None:
            return [self.step(f) for f in frames]
        hints = list(velocity_hints)
        if len(hints) != len(frames):
            raise ValueError(f"velocity_hints: expected one per frame ({len(frames)}), got {len(hints)}")
        return [self.step(f, h) for f, h in zip(frames, hints)]

    @property
    def last_search(self) -> str | None:
        """How the last :meth:`step` searched: ``"full"`` (every map template),
        ``"tracked"`` (the tracking window), or ``None`` when it returned no match or
        searched nothing."""
        return self._states[self._last_part].last_search if self._states else None

    @property
    def map(self) -> Map | None:
        """The map: the given one, or in slam mode the templates learned so far."""
        if self.mode == "localise":
            return self._map
        if not self._states or self._frame_shape is None:
            return None
        with self._busy:  # not while another thread is inside step()
            learned = [state.learned() for state in self._states]
        return Map(learned[0] if len(learned) == 1 else np.hstack(learned), self.params, self._frame_shape)
