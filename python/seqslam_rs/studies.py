"""The studies of Milford, Turner and Corke, "Long exposure localization in darkness using
consumer cameras" (ICRA 2013), each reproducible with one command.

Every study writes a folder with ``report.md`` (the tables, the figures and the exact
command that reproduces it, plus the Python equivalent), the tables as CSV, the figures
as PNG and ``results.json`` with every number. From the command line::

    python -m seqslam_rs study blur VIDEO --out DIR [options]      # the paper's protocol
    python -m seqslam_rs study daynight --reference SRC --query SRC --out DIR [options]
    python -m seqslam_rs study ranks --reference SRC --query SRC --out DIR [options]
    python -m seqslam_rs study sweep --reference SRC --query SRC --param ds --values 5 10 20 --out DIR
    python -m seqslam_rs study compare --reference SRC --query SRC --config paper \\
        --config openseqslam --out DIR

and the same from Python: :func:`blur`, :func:`daynight`, :func:`ranks`, :func:`sweep`,
:func:`compare` (keyword arguments named like the options). ``main(argv)`` is the
command-line entry point (exit status 0 = done, 1 = failure while processing, 2 = bad
usage: invalid options or parameters, missing inputs). An existing output folder is
reused: its files are overwritten.

* ``blur`` (Study 1): simulated exposures of a dense video (moving averages of ``k``
  consecutive frames, :class:`~seqslam_rs.camera.LongExposure`) matched back to the plain
  video; recall and errors per exposure, and the lag of the matches.
* ``daynight`` (Studies 2-4): templates from one traverse, localisation in others, real or
  simulated (effect chains such as ``long:ms=1000+dark:exposure=0.25,gain=1``).
* ``ranks``: the frame-matching analysis of Section V.E (four conditions).
* ``sweep``: one parameter over a list of values, recomputing only what changes.
* ``compare``: several presets or parameter sets on the same data.

Sources (``--reference``/``--query``/``VIDEO``) are anything
:func:`seqslam_rs.io.load_traverse` reads: a folder, a glob pattern or a video file.

Effect chains (``--condition LABEL=CHAIN``, ``--reference-sim``, ``--query-sim``): ``real``
(no effect), or elements joined by ``+``, applied in order:

* ``src:PATH`` - take the frames from ``PATH`` instead of the default source;
* ``long:ms=MS[,period_ms=P][,fps=F]`` or ``long:k=K[,period=P]`` - a long exposure
  (:class:`~seqslam_rs.camera.LongExposure`; ``fps`` defaults to the video's frame rate);
* ``dark:exposure=E,gain=G[,read_noise=R][,full_well=W][,headlight=1][,seed=S]`` - a
  dark consumer camera (:class:`~seqslam_rs.camera.DarkCamera`; ``seed`` defaults to 0).

Effects run at the source resolution (or ``--effects-size``) before the resize, and on
every frame before the ``--every`` subsampling (a long exposure integrates consecutive
frames). A long-exposure frame is dated by the last frame it integrates; its content is
centred ``(k - 1) / 2`` frames earlier, and ``--truth-at`` says which of the two the
ground truth uses (``centre`` by default; the blur study reports both).

Ground truth (``--truth``): ``aligned`` (default: the same frame index of the plain
traverses is the same place, e.g. Nordland), or a file for the plain traverses (as loaded
with ``--every``): ``.csv`` (:func:`seqslam_rs.groundtruth.from_csv`), ``.npy``/``.npz``
(:func:`~seqslam_rs.groundtruth.from_matrix`); or positions (``--gt-positions REF_FILE
QUERY_FILE``: KITTI poses, GPS or x,y CSV, one row per source frame, interpolated at each
loaded frame's source index), where every reference within ``--radius`` metres (25) is
correct and errors are in metres between the positions. The truth is exact; a match is
correct when its error is at most ``--tolerance`` frames (default
:data:`seqslam_rs.evaluate.DEFAULT_TOLERANCE` = 2, 0 with positions); a large error is one
above ``--large-error`` frames (default the tolerance) or ``--large-error-m`` metres.

Protocol: the defaults follow the paper's (Section IV). ``blur`` samples the reference at
1 frame/s (``--reference-fps``), simulates exposures from 132 ms to 10 s and searches
sequences of ``ds = 50``; every study takes ``v_av`` from the frame rates of the traverses
(their timestamps: videos) unless ``--set v_av=`` gives it, and measures the localisation
error at the centre of the matched sequence. Each report has a Protocol section listing
every element, what the run used and whether that follows the paper (``results.json``:
``protocol``, ``"paper"`` or ``"custom"`` with the differences).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import math
import os
import platform
import re
import shlex
import shutil
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm  # type: ignore[import-untyped]

from . import evaluate as ev
from . import groundtruth as gtm
from .camera import DarkCamera, LongExposure, Preprocess
from .io import VIDEO_EXTENSIONS, Traverse, list_images, load_traverse, read_image
from .matching import difference_matrix, match, normalise_neighbourhood, patch_normalise, search
from .params import PRESETS, Params
from .positions import FORMATS, load_pair
from .result import MatchResult

__all__ = [
    "STUDIES",
    "UsageError",
    "Settings",
    "Chain",
    "parse_chain",
    "parse_config",
    "parse_overrides",
    "parse_size",
    "blur",
    "daynight",
    "ranks",
    "sweep",
    "compare",
    "main",
]

#: The studies, by command name.
STUDIES: tuple[str, ...] = ("blur", "daynight", "ranks", "sweep", "compare")

#: Params fields whose change needs new templates (the whole pipeline is rerun).
_TEMPLATE_FIELDS = {"patch_size", "patch_mode", "template_dtype", "sad_scale", "n_threads", "simd"}
#: Params fields of the neighbourhood normalisation (the difference matrix is reused).
_ENHANCE_FIELDS = {"r_window", "enhance", "eps"}


class UsageError(ValueError):
    """Bad study arguments (exit status 2 on the command line)."""


# ---------------------------------------------------------------------------------------
# Parsing of the small specification languages
# ---------------------------------------------------------------------------------------


def parse_size(text: str | Sequence[int]) -> tuple[int, int]:
    """``"64x32"`` (width x height) or ``(64, 32)`` -> ``(64, 32)``."""
    if isinstance(text, str):
        parts = text.lower().replace("×", "x").split("x")
        try:
            w, h = (int(p) for p in parts)
        except ValueError:
            raise UsageError(f"size: expected WIDTHxHEIGHT such as 64x32, got {text!r}") from None
    else:
        try:
            w, h = (int(v) for v in text)
        except (TypeError, ValueError):
            raise UsageError(f"size: expected (width, height), got {text!r}") from None
    if w < 1 or h < 1:
        raise UsageError(f"size: expected positive width and height, got {text!r}")
    return (w, h)


_FIELD_TYPES = {f.name: type(getattr(Params(), f.name)) for f in fields(Params)}
_FIELD_TYPES["n_threads"] = int


def _field_value(name: str, text: Any) -> Any:
    if name not in _FIELD_TYPES:
        raise UsageError(f"{name}: unknown parameter; expected one of {sorted(_FIELD_TYPES)}")
    if not isinstance(text, str):
        return text
    kind = _FIELD_TYPES[name]
    try:
        if kind is int:
            return int(text)
        if kind is float:
            return float(text)
    except ValueError:
        raise UsageError(f"{name}: expected {kind.__name__}, got {text!r}") from None
    return text


def parse_overrides(items: Sequence[str] | Mapping[str, Any] | None) -> dict[str, Any]:
    """``["ds=20", "vmax=1.5"]`` (or a mapping) -> ``{"ds": 20, "vmax": 1.5}``, typed like
    the :class:`Params` fields."""
    if items is None:
        return {}
    if isinstance(items, Mapping):
        return {k: _field_value(k, v) for k, v in items.items()}
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise UsageError(f"--set: expected KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        out[k.strip()] = _field_value(k.strip(), v.strip())
    return out


def _params(preset: str, overrides: Mapping[str, Any]) -> Params:
    try:
        return Params.preset(preset, **overrides)
    except (ValueError, TypeError) as exc:
        raise UsageError(str(exc)) from None


def parse_config(spec: str | Params, label: str | None = None) -> tuple[str, Params, str]:
    """A configuration of the ``compare`` study: ``"[LABEL=]PRESET[,KEY=VALUE...]"`` (e.g.
    ``"long=paper,ds=20"``) or a :class:`Params` -> ``(label, params, spec)``."""
    if isinstance(spec, Params):
        diff = {k: v for k, v in spec.to_dict().items() if getattr(PRESETS["paper"], k, None) != v}
        text = ",".join(["paper"] + [f"{k}={v}" for k, v in diff.items()])
        return (label or text), spec, text
    text = spec.strip()
    head, _, _ = text.partition(",")
    if "=" in head:
        lab, text = text.split("=", 1)
        label = label or lab.strip()
    parts = [p.strip() for p in text.split(",") if p.strip()]
    if not parts:
        raise UsageError(f"config: empty specification {spec!r}")
    preset, rest = parts[0], parts[1:]
    if preset not in PRESETS:
        raise UsageError(f"config {spec!r}: unknown preset {preset!r}; expected one of {sorted(PRESETS)}")
    params = _params(preset, parse_overrides(rest))
    return (label or text), params, text


@dataclass(frozen=True)
class Chain:
    """A parsed effect chain: an optional source override and ``(kind, options)`` effects."""

    source: str | None = None
    effects: tuple[tuple[str, tuple[tuple[str, float], ...]], ...] = ()
    spec: str = "real"

    @property
    def real(self) -> bool:
        return not self.effects


_DARK_KEYS = {"exposure", "gain", "read_noise", "full_well", "headlight", "seed"}
_LONG_KEYS = {"ms", "period_ms", "fps", "k", "period"}


def parse_chain(spec: str) -> Chain:
    """Parses an effect chain such as ``"src:winter+long:ms=1000+dark:exposure=0.25,gain=1"``
    (see the module docstring); ``"real"`` or ``""`` is no effect."""
    text = (spec or "real").strip()
    if text in ("real", ""):
        return Chain(spec="real")
    source = None
    effects = []
    for part in text.split("+"):
        part = part.strip()
        kind, _, rest = part.partition(":")
        kind = kind.strip().lower()
        if kind == "real":
            continue
        if kind == "src":
            if not rest:
                raise UsageError(f"chain {spec!r}: 'src:' needs a path")
            source = rest.strip()
            continue
        if kind not in ("long", "dark"):
            raise UsageError(
                f"chain {spec!r}: unknown element {part!r}; expected real, src:PATH, long:... or dark:..."
            )
        opts: dict[str, float] = {}
        for kv in filter(None, (x.strip() for x in rest.split(","))):
            if "=" not in kv:
                raise UsageError(f"chain {spec!r}: expected KEY=VALUE in {part!r}, got {kv!r}")
            k, v = (x.strip() for x in kv.split("=", 1))
            allowed = _LONG_KEYS if kind == "long" else _DARK_KEYS
            if k not in allowed:
                raise UsageError(f"chain {spec!r}: {kind} has no option {k!r}; expected {sorted(allowed)}")
            try:
                opts[k] = float(v)
            except ValueError:
                raise UsageError(f"chain {spec!r}: {k}={v!r} is not a number") from None
        if kind == "long" and ("ms" in opts) == ("k" in opts):
            raise UsageError(f"chain {spec!r}: long needs exactly one of ms=... or k=...")
        effects.append((kind, tuple(opts.items())))
    return Chain(source=source, effects=tuple(effects), spec=text)


def _build_effects(chain: Chain, fps: float | None) -> tuple[list[Any], float]:
    """Effect objects and the content shift ``sum (k - 1) / 2`` (source frames)."""
    objs: list[Any] = []
    shift = 0.0
    for kind, items in chain.effects:
        o = dict(items)
        try:
            if kind == "long":
                if "k" in o:
                    le = LongExposure(int(o["k"]), int(o.get("period", 1)))
                else:
                    f = o.get("fps", fps)
                    if f is None:
                        raise UsageError(
                            f"chain {chain.spec!r}: long:ms=... needs fps=... for a source "
                            "that is not a video"
                        )
                    le = LongExposure.from_ms(o["ms"], f, o.get("period_ms"))
                objs.append(le)
                shift += (le.k - 1) / 2.0
            else:
                kw: dict[str, Any] = {k: v for k, v in o.items() if k not in ("headlight", "seed")}
                kw["headlight"] = bool(o.get("headlight", 0))
                kw["seed"] = int(o.get("seed", 0))
                objs.append(DarkCamera(**kw))
        except UsageError:
            raise
        except (ValueError, TypeError) as exc:
            raise UsageError(f"chain {chain.spec!r}: {exc}") from None
    return objs, shift


# ---------------------------------------------------------------------------------------
# Settings shared by all studies
# ---------------------------------------------------------------------------------------


@dataclass
class Settings:
    """Options shared by every study (keyword arguments of the study functions).

    Attributes:
        size: frame size ``(Rx, Ry)`` after preprocessing (``--size 64x32``).
        every: keep every ``every``-th frame of each source (after the effects).
        preset, overrides: the :class:`Params` (``--preset``, ``--set KEY=VALUE``).
        truth: ``"aligned"`` or a ground-truth file of the plain traverses.
        one_based: the truth file's indices are 1-based.
        tolerance: a match is correct when its error is ``<= tolerance`` frames (default
            :data:`seqslam_rs.evaluate.DEFAULT_TOLERANCE`, 0 with ``positions``).
        large_error: an error ``> large_error`` frames is "large" (default the tolerance).
        large_error_m: a large error in metres instead (needs ``positions``,
            ``metres_per_frame`` or the blur study's ``speed``).
        denominator: recall denominator, ``"with_truth"`` or ``"all"``.
        statistic: ``"score"`` or ``"ratio"`` swept for PR (default the criterion).
        position: error measured at the ``"centre"`` of the matched sequence (the paper)
            or at the ``"reported"`` pair.
        metres_per_frame: mean reference frame spacing, for errors in metres.
        positions: ``(reference_file, query_file)``: positions of every source frame of
            the reference and the query source (KITTI poses, GPS or x,y CSV,
            :func:`seqslam_rs.positions.load_pair`); the truth is then every reference
            within ``radius`` metres, and errors are in metres between the positions.
        positions_format: ``"auto"`` (detected), ``"kitti"``, ``"gps"`` or ``"xy"``.
        radius: metres, with ``positions`` (default 25).
        ks: K values of recall@K (empty = none).
        effects_size: working resolution ``(w, h)`` of the effects (default: the source's).
        truth_at: ``"centre"`` or ``"end"`` of a long exposure for the ground truth.
        progress: show tqdm progress bars.
        name: dataset name used in titles (default: from the source path).
    """

    size: tuple[int, int] = (64, 32)
    every: int = 1
    preset: str = "paper"
    overrides: dict[str, Any] = field(default_factory=dict)
    truth: str = "aligned"
    one_based: bool = False
    tolerance: float | None = None
    large_error: float | None = None
    large_error_m: float | None = None
    denominator: str = "with_truth"
    statistic: str | None = None
    position: str = "centre"
    metres_per_frame: float | None = None
    positions: tuple[str, str] | None = None
    positions_format: str = "auto"
    radius: float = 25.0
    ks: tuple[int, ...] = (1, 5, 10)
    effects_size: tuple[int, int] | None = None
    truth_at: str = "centre"
    progress: bool = True
    name: str | None = None

    def __post_init__(self) -> None:
        self.size = parse_size(self.size)
        if self.effects_size is not None:
            self.effects_size = parse_size(self.effects_size)
        if isinstance(self.every, bool) or int(self.every) != self.every or self.every < 1:
            raise UsageError(f"every: expected an integer >= 1, got {self.every!r}")
        self.every = int(self.every)
        self.overrides = parse_overrides(self.overrides)
        if self.preset not in PRESETS:
            raise UsageError(f"preset: expected one of {sorted(PRESETS)}, got {self.preset!r}")
        _params(self.preset, self.overrides)
        for name, opts in (
            ("denominator", ev.DENOMINATORS),
            ("position", ev.POSITIONS),
            ("truth_at", ("centre", "end")),
        ):
            if getattr(self, name) not in opts:
                raise UsageError(f"{name}: expected one of {list(opts)}, got {getattr(self, name)!r}")
        if self.statistic is not None and self.statistic not in ev.STATISTICS:
            raise UsageError(f"statistic: expected one of {list(ev.STATISTICS)}, got {self.statistic!r}")
        for name in ("tolerance", "large_error", "large_error_m", "metres_per_frame"):
            v = getattr(self, name)
            if v is not None and (not math.isfinite(float(v)) or float(v) < 0):
                raise UsageError(f"{name}: expected a number >= 0, got {v!r}")
        if not (math.isfinite(float(self.radius)) and float(self.radius) > 0):
            raise UsageError(f"radius: expected a number of metres > 0, got {self.radius!r}")
        if self.positions_format not in FORMATS:
            raise UsageError(
                f"positions_format: expected one of {list(FORMATS)}, got {self.positions_format!r}"
            )
        if self.positions is not None:
            if isinstance(self.positions, (str, os.PathLike)) or len(self.positions) != 2:
                raise UsageError(f"positions: expected (reference_file, query_file), got {self.positions!r}")
            self.positions = (os.fspath(self.positions[0]), os.fspath(self.positions[1]))
            for f in self.positions:
                if not os.path.isfile(f):
                    raise FileNotFoundError(f"positions: position file not found: {f}")
            if self.truth != "aligned":
                raise UsageError("positions replace truth: give one of them")
        self.ks = tuple(int(k) for k in self.ks)
        if any(k < 1 for k in self.ks):
            raise UsageError(f"ks: expected integers >= 1, got {self.ks}")

    @property
    def params(self) -> Params:
        return _params(self.preset, self.overrides)

    @property
    def tol(self) -> float:
        """The tolerance in frames (:func:`seqslam_rs.evaluate.resolve_tolerance`)."""
        return ev.resolve_tolerance(self.tolerance, self.positions is not None)

    @property
    def large(self) -> float:
        """The large-error bound in frames (the tolerance unless ``large_error`` is set)."""
        return self.tol if self.large_error is None else float(self.large_error)


_SETTINGS_DEFAULTS = {f.name: Settings.__dataclass_fields__[f.name] for f in fields(Settings)}


def _settings(kw: dict[str, Any]) -> Settings:
    names = {f.name for f in fields(Settings)}
    bad = sorted(set(kw) - names)
    if bad:
        raise TypeError(f"unknown option(s) {bad}; the common options are {sorted(names)}")
    return Settings(**kw)


# ---------------------------------------------------------------------------------------
# Loading traverses (plain and simulated) and their ground truth
# ---------------------------------------------------------------------------------------


@dataclass
class _Loaded:
    """A loaded traverse and, per frame, its position in the plain traverse of its source."""

    label: str
    source: str
    chain: Chain
    traverse: Traverse
    end_index: np.ndarray  # float64 [n]: plain-traverse index of the last frame integrated
    shift: float  # content shift in plain frames: centre = end - shift
    k: int  # frames per exposure
    fps: float | None

    def __len__(self) -> int:
        return len(self.traverse)

    @property
    def frames(self) -> np.ndarray:
        return self.traverse.frames

    def plain_index(self, at: str) -> np.ndarray:
        return self.end_index - (self.shift if at == "centre" else 0.0)


def _is_video(source: str) -> bool:
    return os.path.isfile(source) and os.path.splitext(source)[1].lower() in VIDEO_EXTENSIONS


def _video_fps(path: str) -> float | None:
    import cv2

    cap = cv2.VideoCapture(path)
    try:
        f = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    finally:
        cap.release()
    return f if math.isfinite(f) and 0 < f < 10000 else None


def _src(source: Any) -> str:
    if isinstance(source, (list, tuple)):
        raise UsageError("sources must be one folder, glob pattern or video path")
    return os.fspath(source)


class _Loader:
    def __init__(self, st: Settings) -> None:
        self.st = st
        self.pre = Preprocess(size=st.size)
        self._cache: dict[tuple[str, str], _Loaded] = {}
        self._positions: tuple[np.ndarray, np.ndarray] | None = None

    def positions(self) -> tuple[np.ndarray, np.ndarray]:
        """The positions of every source frame of the reference and the query, metres."""
        if self._positions is None:
            assert self.st.positions is not None
            try:
                self._positions = load_pair(*self.st.positions, format=self.st.positions_format)
            except ValueError as e:
                raise UsageError(f"positions: {e}") from e
        return self._positions

    def load(self, source: str, chain: Chain | str = "real", label: str = "") -> _Loaded:
        chain = parse_chain(chain) if isinstance(chain, str) else chain
        src = chain.source or source
        key = (src, chain.spec)
        if key in self._cache:
            got = self._cache[key]
            return dataclasses.replace(got, label=label or got.label)
        st = self.st
        video = _is_video(src)
        fps = _video_fps(src) if video else None
        objs, shift = _build_effects(chain, fps)
        k = int(round(2 * shift)) + 1
        if not objs:
            tr = load_traverse(src, self.pre, every=st.every, progress=st.progress)
            end = np.arange(len(tr), dtype=np.float64)
        elif video:
            tr = load_traverse(
                src,
                self.pre,
                every=st.every,
                progress=st.progress,
                effects=objs,
                effects_size=st.effects_size,
            )
            end = np.asarray(tr.names, dtype=np.float64) / st.every
        else:
            paths, _, _ = list_images(src)
            if st.effects_size is not None:
                work = st.effects_size
            else:
                h, w = read_image(paths[0]).shape[:2]
                work = (w, h)
            base = load_traverse(src, Preprocess(size=work), progress=st.progress)
            tr = load_traverse(base.frames, self.pre, every=st.every, effects=objs, progress=st.progress)
            end = np.asarray(tr.names, dtype=np.float64) / st.every
            tr.source = base.source
        out = _Loaded(label or chain.spec, src, chain, tr, end, shift / st.every, k, fps)
        self._cache[key] = out
        return out


def _round_half_up(x: np.ndarray) -> np.ndarray:
    return np.floor(np.asarray(x, dtype=np.float64) + 0.5).astype(np.int64)


def _truth_desc(st: Settings) -> str:
    """What the ground truth of a study is, for its report."""
    if st.positions is not None:
        return (f"positions (`{st.positions[0]}`, `{st.positions[1]}`): every reference within "
                f"{st.radius:g} m of the query")
    return "aligned (the same frame index is the same place)" if st.truth == "aligned" else f"`{st.truth}`"


def _frame_positions(t: _Loaded, xy: np.ndarray, st: Settings, at: str, path: str) -> np.ndarray:
    """float64 ``[len(t), 2]``: the position of every loaded frame, interpolated between
    the rows (source frames) of its position file at the frame's source index."""
    native = t.plain_index(at) * st.every
    if native.size and native.max() > len(xy) - 0.5:
        raise UsageError(
            f"positions: {path} has {len(xy)} rows, but {t.source} has a frame at source index "
            f"{native.max():g} (one row per source frame expected)"
        )
    rows = np.arange(len(xy), dtype=np.float64)
    c = np.clip(native, 0.0, len(xy) - 1.0)
    return np.column_stack([np.interp(c, rows, xy[:, 0]), np.interp(c, rows, xy[:, 1])])


def _truth(
    st: Settings,
    loader: _Loader,
    ref: _Loaded,
    qry: _Loaded,
    at: str | None = None,
    metres_per_frame: float | None = None,
) -> gtm.GroundTruth:
    """Ground truth between two loaded (possibly simulated) traverses, from the truth of
    their plain traverses."""
    at = at or st.truth_at
    if st.positions is not None:
        rxy, qxy = loader.positions()
        return gtm.from_positions(
            _frame_positions(ref, rxy, st, at, st.positions[0]),
            _frame_positions(qry, qxy, st, at, st.positions[1]),
            radius=st.radius,
        )
    mpf = metres_per_frame if metres_per_frame is not None else st.metres_per_frame
    n_r, n_q = len(ref), len(qry)
    plain_both = ref.chain.real and qry.chain.real
    if st.truth == "aligned" and plain_both:
        return gtm.aligned(n_r, n_q, metres_per_frame=mpf)
    qi = _round_half_up(qry.plain_index(at))
    ri = _round_half_up(ref.plain_index(at))
    if st.truth == "aligned":
        plain_refs: Callable[[int], Sequence[int]] = lambda p: [p]  # noqa: E731
        desc = "aligned (same plain frame index = same place)"
    else:
        n_pr = len(ref) if ref.chain.real else len(loader.load(ref.source))
        n_pq = len(qry) if qry.chain.real else len(loader.load(qry.source))
        plain = _truth_file(st, n_pr, n_pq)
        if plain_both:
            return gtm.GroundTruth(plain.references, n_r, n_q, mpf, plain.source)

        def plain_refs(p: int) -> Sequence[int]:
            return plain.references[p].tolist() if 0 <= p < plain.n_query else []

        desc = plain.source
    inverse: dict[int, list[int]] = {}
    for i, p in enumerate(ri.tolist()):
        inverse.setdefault(p, []).append(i)
    lists = [[i for p in plain_refs(int(q)) for i in inverse.get(int(p), [])] for q in qi]
    return gtm.GroundTruth(lists, n_r, n_q, mpf, f"{desc}, truth at exposure {at}")


def _truth_file(st: Settings, n_r: int, n_q: int) -> gtm.GroundTruth:
    path = st.truth
    ext = os.path.splitext(path)[1].lower()
    if ext in (".npy", ".npz"):
        return gtm.from_matrix(path, n_r, n_q, metres_per_frame=st.metres_per_frame)
    return gtm.from_csv(path, n_r, n_q, one_based=st.one_based, metres_per_frame=st.metres_per_frame)


# ---------------------------------------------------------------------------------------
# Command rendering (the exact command and the Python equivalent of every report)
# ---------------------------------------------------------------------------------------


def _default_of(name: str, defaults: Mapping[str, Any]) -> Any:
    if name in defaults:
        return defaults[name]
    f = _SETTINGS_DEFAULTS.get(name)
    if f is None:
        return None
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return f.default


def _cli_value(name: str, v: Any) -> list[str]:
    if name in ("size", "effects_size"):
        return [f"{v[0]}x{v[1]}"]
    if isinstance(v, (list, tuple)):
        return [_num_str(x) for x in v]
    return [_num_str(v)]


def _num_str(v: Any) -> str:
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return str(v)


def _render(
    study: str,
    positional: Sequence[Any],
    opts: Mapping[str, Any],
    defaults: Mapping[str, Any],
    command: str | None,
) -> tuple[str, str]:
    """(shell command, Python equivalent) for the non-default options."""
    changed = {}
    for k, v in opts.items():
        d = _default_of(k, defaults)
        same = v == d or (
            isinstance(v, (list, tuple)) and isinstance(d, (list, tuple)) and list(v) == list(d)
        )
        if not same and v is not None:
            changed[k] = v
    if command is None:
        args = ["python", "-m", "seqslam_rs", "study", study] + [os.fspath(p) for p in positional]
        for k, v in changed.items():
            flag = "--gt-positions" if k == "positions" else "--" + k.replace("_", "-")
            if k == "overrides":
                for kk, vv in v.items():
                    args += ["--set", f"{kk}={vv}"]
            elif k in ("conditions", "configs"):
                for kk, vv in v.items():
                    args += ["--" + k[:-1], f"{kk}={vv}"]
            elif k == "progress":
                args.append("--no-progress")
            elif isinstance(v, bool):
                args.append(flag)
            else:
                args += [flag] + _cli_value(k, v)
        command = shlex.join(args)
    pos = ", ".join(repr(os.fspath(p)) for p in positional)
    kws = ", ".join(f"{k}={_py(v)}" for k, v in changed.items())
    call = ", ".join(x for x in (pos, kws) if x)
    py = f"from seqslam_rs import studies\n\nstudies.{study}({call})"
    return command, py


def _py(v: Any) -> str:
    if isinstance(v, tuple):
        return repr(list(v))
    if isinstance(v, float) and v.is_integer():
        return repr(int(v))
    return repr(v)


# ---------------------------------------------------------------------------------------
# Report writing
# ---------------------------------------------------------------------------------------


def _fmt(v: Any, digits: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        if math.isnan(v):
            return "-"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:.{digits}f}"
    return str(v)


def _pct(v: float | None) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:.1f}%"


def _jsonable(x: Any) -> Any:
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        f = float(x)
        return None if math.isnan(f) else (("inf" if f > 0 else "-inf") if math.isinf(f) else f)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, Path):
        return os.fspath(x)
    return x


_FLAT_LIST = re.compile(r"\[((?:\s*(?:-?[0-9][0-9.eE+-]*|null|true|false|\"[^\"\[\]{}]*\"),?)+)\s*\]")


def _png_bytes(fig: Any, dpi: int = 110, limit: int = 250_000) -> bytes:
    """A figure as PNG; one larger than ``limit`` bytes (the noisy difference matrices)
    becomes a 256-colour palette PNG instead, about a third of the size."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    data = buf.getvalue()
    if len(data) <= limit:
        return data
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - Pillow comes with matplotlib
        return data
    out = io.BytesIO()
    with Image.open(io.BytesIO(data)) as im:
        q = im.convert("RGB").quantize(colors=256, method=Image.Quantize.FASTOCTREE)
        q.save(out, format="png", optimize=True)
    return out.getvalue()


def _flat(m: re.Match) -> str:
    try:
        return json.dumps(json.loads("[" + m.group(1) + "]"))
    except ValueError:  # pragma: no cover - an odd string: keep the original lines
        return m.group(0)


class _Report:
    """A study's report, built in memory and written by :meth:`write` into a temporary
    folder beside ``out`` that then replaces ``out``: a study that fails or is
    interrupted leaves no partial folder (an earlier ``out`` stays as it was)."""

    def __init__(self, out: str | os.PathLike, study: str, title: str) -> None:
        self.out = Path(out)
        self.study = study
        self.lines: list[str] = [f"# {title}", ""]
        self.tables: list[str] = []
        self.figures: list[str] = []
        self.pages: list[str] = []
        self._files: dict[str, bytes] = {}
        self._runs: list[tuple[str, str, MatchResult, Any, Any, Any]] = []
        self._run_settings: Settings | None = None

    def h(self, text: str, level: int = 2) -> None:
        self.lines += ["#" * level + " " + text, ""]

    def p(self, text: str) -> None:
        self.lines += [text, ""]

    def code(self, text: str, lang: str = "") -> None:
        self.lines += [f"```{lang}", text, "```", ""]

    def table(
        self,
        headers: Sequence[str],
        rows: Sequence[Sequence[Any]],
        name: str | None = None,
        caption: str | None = None,
    ) -> None:
        if caption:
            self.p(caption)
        self.lines.append("| " + " | ".join(headers) + " |")
        self.lines.append("|" + "|".join("---" for _ in headers) + "|")
        for r in rows:
            self.lines.append("| " + " | ".join(str(c) for c in r) + " |")
        self.lines.append("")
        if name:
            fn = f"{name}.csv"
            buf = io.StringIO(newline="")
            w = csv.writer(buf)
            w.writerow(headers)
            w.writerows(rows)
            self._files[fn] = buf.getvalue().encode("utf-8")
            self.tables.append(fn)
            self.p(f"(Table file: [`{fn}`]({fn}).)")

    def figure(self, fig: Any, name: str, caption: str) -> None:
        fn = f"{name}.png"
        self._files[fn] = _png_bytes(fig)
        self.figures.append(fn)
        self.lines += [f"![{caption}]({fn})", "", f"*{caption}*", ""]

    def browser(self, runs: Sequence[tuple[str, MatchResult, Any, Any, Any]],
                st: Settings) -> None:
        """One match-browser page (:mod:`seqslam_rs.viewer`) per ``(label, result,
        reference, query, ground truth)`` run in ``pages/``, linked from the report; a
        match counts correct as in the study (tolerance and position of ``st``)."""
        if not runs:
            return
        links = []
        self._run_settings = st
        for i, (label, r, ref, qry, gt) in enumerate(runs):
            fn = f"pages/run{i}.html"
            self._runs.append((fn, label, r, ref, qry, gt))
            self.pages.append(fn)
            links.append(f"[{label}]({fn})")
        self.h("Match browser")
        self.p("One page per run to browse every query (its frame, the matched and the true "
               "reference, the trajectory; keys left/right and n/p): " + ", ".join(links) + ".")

    def write(self, results: dict[str, Any]) -> dict[str, Any]:
        """Writes everything (report.md, results.json, tables, figures, pages) and
        commits the folder; returns ``results`` with the file list."""
        from .result import fresh_dir, replace_dir
        from .viewer import write_html

        results["files"] = {"report": "report.md", "tables": self.tables, "figures": self.figures,
                            "pages": self.pages}
        text = json.dumps(_jsonable(results), indent=1)
        # one line per list of scalars: readable, and a tenth of the size
        text = _FLAT_LIST.sub(_flat, text)
        self.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = fresh_dir(self.out.parent, f".{self.out.name}.tmp-")
        try:
            for fn, data in self._files.items():
                (tmp / fn).write_bytes(data)
            st = self._run_settings
            if st is not None:
                (tmp / "pages").mkdir()
                for fn, label, r, ref, qry, gt in self._runs:
                    write_html(tmp / fn, r, ref, qry, gt, st.tol,
                               title=f"{self.study}: {label}", position=st.position)
            (tmp / "report.md").write_text("\n".join(self.lines).rstrip() + "\n", encoding="utf-8")
            (tmp / "results.json").write_text(text + "\n", encoding="utf-8")
            replace_dir(tmp, self.out)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return results


def _header(rep: _Report, study: str, command: str, python: str, what: str) -> None:
    from . import __version__

    rep.p(what)
    rep.p(
        f"Generated by `seqslam_rs.studies.{study}` (seqslam_rs {__version__}). Every number "
        "below was computed by this run and is also in [`results.json`](results.json)."
    )
    rep.h("Reproduce")
    rep.p("From the repository root:")
    rep.code(command, "sh")
    rep.p("or from Python:")
    rep.code(python, "python")


def _definitions(rep: _Report, st: Settings, extra: str = "") -> None:
    den = "queries with ground truth" if st.denominator == "with_truth" else "all queries"
    where = (
        "centre of the matched sequence (as the paper does)"
        if st.position == "centre"
        else "reported (query, reference) pair"
    )
    rep.h("Definitions")
    truth = (
        f"its matched reference lies within {st.radius:g} m of the query's position (ground "
        "truth from positions)" + (f" or within {st.tol:g} frames of such a reference" if st.tol else "")
        if st.positions is not None
        else f"its localisation error is at most {st.tol:g} frames"
    )
    large = f"{st.large_error_m:g} m" if st.large_error_m is not None else f"{st.large:g} frames"
    lines = [
        f"- A match is **correct** when {truth}. The error is the ground-truth distance "
        f"(reference frames) between the matched reference and the closest correct one, "
        f"measured at the {where}"
        + ("; in metres, the distance between the two frames' positions." if st.positions else "."),
        f"- Precision-recall: the threshold is swept over the per-query "
        f"{st.statistic or 'criterion statistic (score for the paper preset, ratio for openseqslam)'}"
        f" (lower = more confident). Recall denominator: **{den}**; queries without a full "
        "sequence (the first frames) stay in it, so the *maximum achievable recall* is below 100%.",
        "- AUC: `np.trapezoid(precision, recall)` over the curve starting at (recall 0, precision 1).",
        "- *Recall@100%P*: largest recall with no false positive.",
        f"- *Max recall w/o large errors* (the paper's Tables III-IV): the largest threshold at "
        f"which no accepted match has an error > {large} (a query without truth "
        "counts as a large error); recall = accepted / denominator, with the mean and maximum "
        "error of the accepted matches.",
    ]
    if st.ks:
        lines.append(
            "- *Recall@K*: a correct reference among the K best distinct sequence anchors "
            "(anchors farther apart than `r_exclude // 2`), or among the K best single images "
            "(raw difference matrix)."
        )
    if extra:
        lines.append(extra)
    rep.p("\n".join(lines))


def _protocol(rep: _Report, elements: Sequence[tuple[str, str, str, bool]]) -> dict[str, Any]:
    """Writes the report's Protocol section: for each element of the paper's protocol
    (Section IV) ``(element, this run, the paper, follows)``; returns it for results.json
    (``name`` is ``"paper"`` when every element follows the paper, else ``"custom"``)."""
    differ = [name for name, _, _, ok in elements if not ok]
    rep.h("Protocol")
    if differ:
        rep.p(f"**Custom protocol**: differs from the paper's (Section IV) in {', '.join(differ)}.")
    else:
        rep.p("**The paper's protocol** (Section IV).")
    rep.table(
        ["element", "this run", "the paper", "follows the paper"],
        [[n, used, paper, "yes" if ok else "**no**"] for n, used, paper, ok in elements],
    )
    return {
        "name": "custom" if differ else "paper",
        "differences": differ,
        "elements": [{"element": n, "used": u, "paper": pp, "follows": ok} for n, u, pp, ok in elements],
    }


def _error_elements(st: Settings) -> list[tuple[str, str, str, bool]]:
    """The protocol elements of the evaluation shared by every study."""
    where = "centre of the matched sequence" if st.position == "centre" else "reported pair"
    if st.positions is not None:
        correct = f"within {st.radius:g} m (positions)"
    else:
        correct = f"within {st.tol:g} frames"
    large = f"> {st.large_error_m:g} m" if st.large_error_m is not None else f"> {st.large:g} frames"
    return [
        ("localisation error measured at", where, "centre of the matched sequence", st.position == "centre"),
        ("correct match", correct, "frames or metres", True),
        ("large error", large, "frames or metres", True),
    ]


def _calibrate(st: Settings, p: Params, ref: _Loaded, qry: _Loaded) -> tuple[Params, str, bool]:
    """``p`` with ``v_av`` from the frame rates of the two traverses as loaded (their frame
    timestamps: videos), unless ``--set v_av`` gave it; with a description of where ``v_av``
    came from and whether that follows the paper (the frame-rate calibration)."""
    from .camera import frame_rate, velocity_ratio

    if "v_av" in st.overrides:
        return p, f"{p.v_av:g} (set)", False
    fr, fq = frame_rate(ref.traverse.timestamps), frame_rate(qry.traverse.timestamps)
    if fr is None or fq is None:
        return p, f"{p.v_av:g} (the preset's: no frame rates, not videos)", True
    v = velocity_ratio(fps_reference=fr, fps_query=fq)
    return p.replace(v_av=v), f"{v:.3g} from the frame rates ({fr:.3g} / {fq:.3g} frames/s)", True


def _params_table(rep: _Report, params: Mapping[str, Params]) -> None:
    base = PRESETS["paper"]
    names = [f.name for f in fields(Params)]
    diffs = sorted({n for p in params.values() for n in names if getattr(p, n) != getattr(base, n)})
    if not diffs:
        rep.p("Parameters: the `paper` preset (Table II of the paper), unchanged.")
        return
    rep.p("Parameters (the fields that differ from the `paper` preset in at least one run):")
    rows = [[lab] + [_fmt(getattr(p, n), 4) for n in diffs] for lab, p in params.items()]
    rep.table(["run"] + diffs, rows)


def _inputs(rep: _Report, items: Sequence[tuple[str, _Loaded]], gt_desc: str) -> list[dict]:
    rows, out = [], []
    for role, t in items:
        fr = t.frames
        rows.append([role, f"`{t.source}`", t.chain.spec, len(t), f"{fr.shape[2]}x{fr.shape[1]}"])
        out.append(
            {
                "role": role,
                "source": t.source,
                "chain": t.chain.spec,
                "frames": len(t),
                "size": [int(fr.shape[2]), int(fr.shape[1])],
                "k": t.k,
            }
        )
    rep.table(["role", "source", "simulation", "frames", "size"], rows)
    rep.p(f"Ground truth: {gt_desc}.")
    return out


def _eval_row(e: ev.Evaluation, with_k: bool, ks: Sequence[int]) -> list[str]:
    nle = e.no_large_errors
    row = [
        str(e.n_query),
        _pct(e.max_achievable_recall),
        _fmt(e.auc),
        _pct(e.recall_at_100p.recall),
        f"{_fmt(e.best_f1.f1)} (P {_pct(e.best_f1.precision)}, R {_pct(e.best_f1.recall)})",
        _pct(nle.recall),
        _fmt(nle.mean_error, 2),
        _fmt(nle.max_error, 1),
    ]
    if e.metres_per_frame is not None or e.metres_from_positions:
        row += [_fmt(nle.mean_error_m, 1), _fmt(nle.max_error_m, 1)]
    if with_k and e.recall_at_k is not None and e.recall_at_k_single is not None:
        row += [
            " / ".join(_pct(e.recall_at_k[k]) for k in ks),
            " / ".join(_pct(e.recall_at_k_single[k]) for k in ks),
        ]
    return row


def _eval_headers(metres: bool, ks: Sequence[int]) -> list[str]:
    h = [
        "queries",
        "max achievable recall",
        "AUC",
        "recall@100%P",
        "best F1",
        "max recall w/o large errors",
        "mean error (frames)",
        "max error (frames)",
    ]
    if metres:
        h += ["mean error (m)", "max error (m)"]
    if ks:
        kk = "/".join(str(k) for k in ks)
        h += [f"recall@{kk} (sequences)", f"recall@{kk} (single image)"]
    return h


def _evaluate(
    r: MatchResult, gt: gtm.GroundTruth, st: Settings, metres_per_frame: float | None = None
) -> ev.Evaluation:
    return ev.evaluate(
        r,
        gt,
        tolerance=st.tol,
        large_error=st.large,
        large_error_m=st.large_error_m,
        statistic=st.statistic,
        denominator=st.denominator,
        position=st.position,
        metres_per_frame=metres_per_frame,
        ks=st.ks or None,
    )


def _match(ref: np.ndarray, qry: np.ndarray, p: Params, keep: bool) -> tuple[MatchResult, float]:
    t0 = time.perf_counter()
    r = match(ref, qry, params=p, keep_matrices=keep)
    return r, time.perf_counter() - t0


def _example_pairs(r: MatchResult, e: ev.Evaluation, n: int) -> list[tuple[int, int, str]]:
    """Up to n (query, matched reference, label) pairs spread over the traverse."""
    idx = r.reference_index
    cand = np.flatnonzero(idx >= 0)
    if n <= 0 or cand.size == 0:
        return []
    pick = cand[np.linspace(0, cand.size - 1, min(n, cand.size)).round().astype(int)]
    out = []
    for q in np.unique(pick):
        lab = "correct" if e.correct[q] else "wrong"
        out.append((int(q), int(idx[q]), f"({lab})"))
    return out


def _dataset_name(st: Settings, source: str) -> str:
    if st.name:
        return st.name
    p = Path(source)
    return p.stem if p.suffix else (p.parent.name + "/" + p.name if p.parent.name else p.name)


def _meta(study: str, command: str, python: str, st: Settings, t0: float) -> dict[str, Any]:
    from . import __version__

    return {
        "study": study,
        "command": command,
        "python": python,
        "settings": {f.name: getattr(st, f.name) for f in fields(Settings)},
        "versions": {"seqslam_rs": __version__, "numpy": np.__version__, "python": platform.python_version()},
        "elapsed_s": time.perf_counter() - t0,
    }


#: PR curves longer than this are thinned in results.json (the metrics use the full curve).
CURVE_POINTS = 1000


def _eval_json(e: ev.Evaluation) -> dict[str, Any]:
    return e.to_dict(curve=True, max_points=CURVE_POINTS)


# ---------------------------------------------------------------------------------------
# Study 1: blur
# ---------------------------------------------------------------------------------------

#: Study 1 of the paper (Section IV): exposures from 132 ms to 10 s, ...
PAPER_EXPOSURES_MS: tuple[float, ...] = (132, 250, 500, 1000, 2000, 5000, 10000)
#: ... the reference video sampled at 1 frame per second, ...
PAPER_REFERENCE_FPS: float = 1.0
#: ... and sequences of ds = 50 frames.
PAPER_BLUR_DS: int = 50

_BLUR_DEFAULTS: dict[str, Any] = {
    "exposures_ms": list(PAPER_EXPOSURES_MS),
    "reference_fps": None,
    "speed": None,
    "fps": None,
}


def _positive(name: str, v: Any) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        x = math.nan
    if not (math.isfinite(x) and x > 0):
        raise UsageError(f"{name}: expected a positive number, got {v!r}")
    return x


def blur(
    video: str | os.PathLike,
    out: str | os.PathLike,
    *,
    exposures_ms: Sequence[float] = PAPER_EXPOSURES_MS,
    reference_fps: float | None = None,
    speed: float | None = None,
    fps: float | None = None,
    command: str | None = None,
    **settings: Any,
) -> dict[str, Any]:
    """Study 1: motion blur of long exposures, simulated from a dense video.

    The reference is the plain video sampled at ``reference_fps``; each query traverse is
    the same video seen through a ``LongExposure`` of ``exposures_ms`` (moving average of
    ``k = round(ms * fps / 1000)`` consecutive video frames), sampled at the same spacing.
    Recall and errors are reported with the ground truth at the exposure's **end** (the
    frame's time stamp: what an online localiser must report) and at its **centre** (lag
    removed), and the lag itself: the mean signed offset of the matches from the exposure
    end (expected ``-(k - 1) / 2`` video frames).

    The defaults are the paper's protocol (Section IV): the reference at 1 frame/s,
    exposures from 132 ms to 10 s, ``ds = 50``, ``v_av`` from the frame rates, errors at
    the centre of the matched sequence, correct within the tolerance
    (:data:`seqslam_rs.evaluate.DEFAULT_TOLERANCE` frames); the report's Protocol section
    lists each element and whether the run follows it. ``every`` (in ``settings``) instead
    of ``reference_fps`` keeps every ``every``-th video frame; ``overrides`` (``--set``)
    ``ds=`` or ``v_av=`` replace the protocol's.

    Args:
        video: a video file (dense: consecutive frames overlap strongly), at least
            ``ds + 1`` reference frames long.
        out: output folder.
        exposures_ms: simulated exposure times, milliseconds.
        reference_fps: reference frames per second of video (default 1; not with
            ``every``).
        speed: vehicle speed in m/s, for errors in metres (``speed * every / fps`` metres
            per reference frame); or give ``metres_per_frame`` or ``positions``.
        fps: frame rate of the video (default: read from the file).
        command: the command line recorded in the report (default: rendered from the
            arguments).
        **settings: the common options of :class:`Settings`.

    Returns:
        The dict written to ``results.json``.
    """
    t0 = time.perf_counter()
    video = _src(video)
    if not os.path.exists(video):
        raise FileNotFoundError(f"blur: video file not found: {video}")
    if not _is_video(video):
        raise UsageError(f"blur: {video} is not a video file ({', '.join(VIDEO_EXTENSIONS)})")
    native = _positive("fps", fps) if fps is not None else _video_fps(video)
    if native is None:
        raise UsageError("blur: the video reports no frame rate; pass fps")
    if "every" in settings:
        if reference_fps is not None:
            raise UsageError("blur: give every or reference_fps, not both")
    else:
        rate = PAPER_REFERENCE_FPS if reference_fps is None else _positive("reference_fps", reference_fps)
        if rate > native:
            raise UsageError(f"reference_fps: {rate:g} exceeds the video's {native:g} frames/s")
        settings["every"] = max(1, int(round(native / rate)))
    settings["overrides"] = {"ds": PAPER_BLUR_DS, **parse_overrides(settings.get("overrides"))}
    st = _settings(settings)
    exps = [float(e) for e in exposures_ms]
    if not exps or min(exps) <= 0:
        raise UsageError(f"exposures_ms: expected positive numbers, got {exposures_ms!r}")
    opts = {
        "exposures_ms": [_num(e) for e in exps],
        "reference_fps": None,
        "speed": speed,
        "fps": fps,
        **{f.name: getattr(st, f.name) for f in fields(Settings)},
    }
    opts["overrides"] = dict(st.overrides)
    cmd, py = _render("blur", [video, out], opts, _BLUR_DEFAULTS, command)
    mpf = st.metres_per_frame
    if speed is not None:
        mpf = float(speed) * st.every / native
    p = st.params
    loader = _Loader(st)
    ref = loader.load(video, "real", "reference")
    if len(ref) <= p.ds:
        raise UsageError(
            f"blur: {video} gives {len(ref)} reference frames (1 every {st.every} of its video "
            f"frames at {native:g} frames/s), too few for sequences of ds = {p.ds}: use a longer "
            "video, or a denser reference (--every N or --reference-fps HZ) and a shorter "
            "sequence (--set ds=K)"
        )
    name = _dataset_name(st, video)
    rep = _Report(out, "blur", f"Study 1 (blur): simulated long exposures, {name}")
    _header(
        rep,
        "blur",
        cmd,
        py,
        "Long exposures simulated by averaging consecutive frames of a dense video, "
        "matched back to the plain video (the fixed-exposure reference).",
    )
    keep = bool(st.ks)
    runs = []
    evals_end: dict[str, ev.Evaluation] = {}
    evals_c: dict[str, ev.Evaluation] = {}
    results_by_label: dict[str, MatchResult] = {}
    pages: list[tuple[str, MatchResult, Any, Any, Any]] = []
    x_by_label: dict[str, np.ndarray] = {}
    loaded = []
    for ms in tqdm(exps, desc="exposures", disable=not st.progress):
        chain = parse_chain(f"long:ms={_num_str(ms)},fps={_num_str(native)}")
        q = loader.load(video, chain, f"{_num_str(ms)} ms")
        loaded.append((f"query {_num_str(ms)} ms", q))
        gt_end = _truth(st, loader, ref, q, "end", mpf)
        gt_c = _truth(st, loader, ref, q, "centre", mpf)
        p_run, v_desc, v_ok = _calibrate(st, p, ref, q)
        r, secs = _match(ref.frames, q.frames, p_run, keep)
        pages.append((f"{_num_str(ms)} ms", r, ref, q, gt_c))
        e_end = _evaluate(r, gt_end, st, mpf)
        e_c = _evaluate(r, gt_c, st, mpf)
        lab = f"{_num_str(ms)} ms"
        evals_end[lab], evals_c[lab] = e_end, e_c
        results_by_label[lab] = r
        x_by_label[lab] = q.end_index
        off_end = ev.match_offsets(r, gt_end, st.position) * st.every  # native frames
        off_c = ev.match_offsets(r, gt_c, st.position) * st.every
        fin = np.isfinite(off_end)
        inl = fin & (np.abs(off_c) <= st.large * st.every)
        k = q.k
        lag = {
            "k": k,
            "expected_lag_frames": -(k - 1) / 2,
            "expected_lag_ms": -(k - 1) / 2 * 1000 / native,
            "mean_lag_frames_inliers": float(off_end[inl].mean()) if inl.any() else None,
            "median_lag_frames_all": float(np.median(off_end[fin])) if fin.any() else None,
            "mean_lag_frames_all": float(off_end[fin].mean()) if fin.any() else None,
            "n_inliers": int(inl.sum()),
            "n_matched": int(fin.sum()),
        }
        if lag["mean_lag_frames_inliers"] is not None:
            lag["mean_lag_ms_inliers"] = lag["mean_lag_frames_inliers"] * 1000 / native
        runs.append(
            {
                "exposure_ms": ms,
                "k": k,
                "n_query": len(q),
                "match_seconds": secs,
                "truth_end": _eval_json(e_end),
                "truth_centre": _eval_json(e_c),
                "lag": lag,
            }
        )

    ref_rate = native / st.every
    lo, hi = min(exps), max(exps)
    protocol = _protocol(
        rep,
        [
            ("reference frames", f"1 every {st.every} video frames ({ref_rate:.3g} per second)",
             f"{PAPER_REFERENCE_FPS:g} frame/s", abs(ref_rate / PAPER_REFERENCE_FPS - 1) <= 0.05),
            ("exposures", f"{_num_str(lo)} ms to {_num_str(hi)} ms ({len(exps)})", "132 ms to 10 s",
             abs(lo / PAPER_EXPOSURES_MS[0] - 1) <= 0.05 and abs(hi / PAPER_EXPOSURES_MS[-1] - 1) <= 0.05),
            ("sequence length ds", str(p.ds), str(PAPER_BLUR_DS), p.ds == PAPER_BLUR_DS),
            ("V_av", v_desc, "from the frame rates", v_ok),
            *_error_elements(st),
        ],
    )
    p = p_run
    rep.h("Inputs")
    inputs = _inputs(
        rep,
        [("reference", ref)] + loaded,
        f"the plain video frame at the same time (aligned, every {st.every}); "
        f"{st.every} video frame(s) per reference frame at {native:g} fps"
        + (f"; {mpf:g} m per reference frame" if mpf else ""),
    )
    _params_table(rep, {"all": p})
    rep.h("Results")
    ks = st.ks
    metres = mpf is not None or st.positions is not None
    rows = [
        [lab, str(run["k"])] + _eval_row(evals_end[lab], True, ks)
        for lab, run in zip(evals_end, runs, strict=True)
    ]
    rep.table(
        ["exposure", "k frames"] + _eval_headers(metres, ks),
        rows,
        "exposures_truth_end",
        "**Ground truth at the exposure end** (the frame's time stamp; includes the lag). "
        "Errors in reference frames.",
    )
    rows = [
        [lab, str(run["k"])] + _eval_row(evals_c[lab], True, ks)
        for lab, run in zip(evals_c, runs, strict=True)
    ]
    rep.table(
        ["exposure", "k frames"] + _eval_headers(metres, ks),
        rows,
        "exposures_truth_centre",
        "**Ground truth at the exposure centre** (the lag removed).",
    )
    rows = []
    for lab, run in zip(evals_end, runs, strict=True):
        lg = run["lag"]
        rows.append(
            [
                lab,
                str(lg["k"]),
                _fmt(lg["expected_lag_frames"], 1),
                _fmt(lg.get("mean_lag_frames_inliers"), 2),
                _fmt(lg["median_lag_frames_all"], 1),
                _fmt(lg["expected_lag_ms"], 0),
                _fmt(lg.get("mean_lag_ms_inliers"), 0),
                f"{lg['n_inliers']}/{lg['n_matched']}",
            ]
        )
    rep.table(
        [
            "exposure",
            "k",
            "expected lag (video frames)",
            "measured mean lag (inliers)",
            "median lag (all matches)",
            "expected lag (ms)",
            "measured lag (ms)",
            "inliers/matches",
        ],
        rows,
        "lag",
        "**Lag**: signed offset of the matched reference from the exposure end, in video "
        "frames (negative = the match lies behind the time stamp). A long exposure's "
        "frame is the mean of the last k frames, so its content is centred "
        "(k - 1)/2 frames back. *Inliers*: matches within the large-error bound "
        f"({st.large:g} reference frames) of the exposure centre.",
    )
    from . import plots

    rep.figure(
        plots.plot_pr_curves(
            {k: e.curve for k, e in evals_end.items()}, title=f"PR, truth at exposure end ({name})"
        ),
        "pr_truth_end",
        "Precision-recall per exposure, ground truth at the exposure end.",
    )
    rep.figure(
        plots.plot_pr_curves(
            {k: e.curve for k, e in evals_c.items()}, title=f"PR, truth at exposure centre ({name})"
        ),
        "pr_truth_centre",
        "Precision-recall per exposure, ground truth at the exposure centre.",
    )
    mid = len(ref) // 2
    span = max(10, len(ref) // 8)
    fig = plots.plot_matches(
        {k: r.reference_index for k, r in results_by_label.items()},
        gtm.aligned(len(ref), len(ref)),
        x=x_by_label,
        zoom=(mid - span // 2, mid + span // 2),
        xlabel="query exposure end (reference frame units)",
        show_rejected=False,
        title=f"Matches per exposure: the lag (cf. paper Fig. 5), {name}",
    )
    rep.figure(
        fig,
        "matches_lag",
        "Matched reference against the query's exposure end; the grey band is the "
        "time stamp (end) truth. Longer exposures match further back.",
    )
    fig = plots.plot_sweep(
        exps,
        {
            "lag (video frames)": {
                "measured mean (inliers)": [r["lag"]["mean_lag_frames_inliers"] for r in runs],
                "median (all matches)": [r["lag"]["median_lag_frames_all"] for r in runs],
                "expected -(k-1)/2": [r["lag"]["expected_lag_frames"] for r in runs],
            },
            "recall": {
                "recall@100%P, truth at end": [e.recall_at_100p.recall for e in evals_end.values()],
                "recall@100%P, truth at centre": [e.recall_at_100p.recall for e in evals_c.values()],
                "max recall w/o large errors, end": [e.no_large_errors.recall for e in evals_end.values()],
            },
        },
        xlabel="exposure (ms)",
        title=f"Blur study: lag and recall against exposure ({name})",
    )
    rep.figure(fig, "lag_and_recall", "Lag and recall against the exposure time.")
    longest = list(results_by_label)[-1]
    r_long = results_by_label[longest]
    if r_long.difference is not None:
        fig = plots.plot_difference_matrix(
            r_long.difference,
            r_long.normalised,
            r_long,
            title=f"{longest} exposure ({name})",
            accepted=evals_c[longest].correct,
            labels=("correct (centre truth)", "wrong"),
        )
        rep.figure(
            fig,
            "matrix_longest",
            f"Difference matrices of the {longest} exposure, raw and normalised, with the "
            "matches (filled: correct against the centre truth).",
        )
    _definitions(
        rep,
        st,
        "- Errors are in reference frames (one reference frame = "
        f"{st.every} video frame(s)); lags in video frames.",
    )
    rep.browser(pages, st)
    res = _meta("blur", cmd, py, st, t0)
    res.update(
        {"inputs": inputs, "fps": native, "metres_per_frame": mpf, "params": p.to_dict(),
         "protocol": protocol, "runs": runs}
    )
    return rep.write(res)


def _num(x: float) -> float | int:
    return int(x) if float(x).is_integer() else float(x)


# ---------------------------------------------------------------------------------------
# Studies 2-4: day/night (any combination of real and simulated conditions)
# ---------------------------------------------------------------------------------------

_DN_DEFAULTS: dict[str, Any] = {"conditions": None, "reference_sim": "real", "pairs": 4}


def daynight(
    reference: str | os.PathLike,
    query: str | os.PathLike | None,
    out: str | os.PathLike,
    *,
    conditions: Mapping[str, str] | Sequence[str] | None = None,
    reference_sim: str = "real",
    pairs: int = 4,
    command: str | None = None,
    **settings: Any,
) -> dict[str, Any]:
    """Studies 2-4: templates learned from one traverse, localisation in others.

    Args:
        reference: the reference source (folder, glob or video).
        query: the default source of the query conditions (None: the reference itself,
            e.g. to localise in simulated night versions of the day traverse).
        out: output folder.
        conditions: ``{label: chain}`` (or ``["label=chain", ...]``); each is one query
            traverse: ``"real"`` = the query source as recorded, or an effect chain (module
            docstring), e.g. ``"long:ms=1000+dark:exposure=0.25,gain=1"``. Default
            ``{"query": "real"}``.
        reference_sim: an effect chain for the reference (default ``"real"``).
        pairs: number of example frame pairs shown per condition.
        **settings: the common options of :class:`Settings`.
    """
    t0 = time.perf_counter()
    st = _settings(settings)
    reference = _src(reference)
    query = reference if query is None else _src(query)
    conds = _conditions(conditions)
    opts = {
        "query": None,
        "conditions": conds,
        "reference_sim": reference_sim,
        "pairs": pairs,
        **{f.name: getattr(st, f.name) for f in fields(Settings)},
    }
    cmd, py = _render_two("daynight", reference, query, out, opts, _DN_DEFAULTS, command)
    p = st.params
    loader = _Loader(st)
    ref = loader.load(reference, reference_sim, "reference")
    name = st.name or _dataset_name(st, reference)
    rep = _Report(out, "daynight", f"Day/night study: {name}")
    _header(
        rep,
        "daynight",
        cmd,
        py,
        "Templates learned from one traverse, localisation in other traverses, real or "
        "simulated (paper Studies 2-4).",
    )
    keep = True
    evals: dict[str, ev.Evaluation] = {}
    runs, loaded, results = [], [], {}
    gts = {}
    run_params: dict[str, Params] = {}
    v_avs: list[tuple[str, bool]] = []
    for lab, spec in tqdm(list(conds.items()), desc="conditions", disable=not st.progress):
        q = loader.load(query, spec, lab)
        loaded.append((f"query: {lab}", q))
        gt = _truth(st, loader, ref, q)
        run_params[lab], v_desc, v_ok = _calibrate(st, p, ref, q)
        v_avs.append((f"{lab}: {v_desc}", v_ok))
        r, secs = _match(ref.frames, q.frames, run_params[lab], keep)
        e = _evaluate(r, gt, st)
        evals[lab], results[lab], gts[lab] = e, r, gt
        runs.append(
            {
                "condition": lab,
                "chain": spec,
                "n_query": len(q),
                "match_seconds": secs,
                "v_av": run_params[lab].v_av,
                "evaluation": _eval_json(e),
            }
        )
    protocol = _protocol(
        rep,
        [
            ("V_av", "; ".join(d for d, _ in v_avs), "from the frame rates", all(ok for _, ok in v_avs)),
            *_error_elements(st),
        ],
    )
    rep.h("Inputs")
    gt_desc = _truth_desc(st)
    if any(not q.chain.real for _, q in loaded) or not ref.chain.real:
        gt_desc += f", mapped to the simulated traverses by frame time (truth at the exposure {st.truth_at})"
    inputs = _inputs(rep, [("reference", ref)] + loaded, gt_desc)
    _params_table(rep, run_params)
    rep.h("Results")
    metres = st.metres_per_frame is not None or st.positions is not None
    rows = [[lab] + _eval_row(e, True, st.ks) for lab, e in evals.items()]
    rep.table(["condition"] + _eval_headers(metres, st.ks), rows, "conditions")
    from . import plots

    rep.figure(
        plots.plot_pr_curves(
            {k: e.curve for k, e in evals.items()},
            points={k: e.recall_at_100p for k, e in evals.items()},
            title=f"Precision-recall ({name})",
        ),
        "pr_curves",
        "Precision-recall per condition (dots: recall at 100% precision).",
    )
    for i, (lab, r) in enumerate(results.items()):
        e = evals[lab]
        acc = np.zeros(len(r), dtype=bool)
        acc[:] = (np.asarray(r.reference_index) >= 0) & (
            np.nan_to_num(np.asarray(getattr(r, e.statistic), dtype=float), nan=np.inf)
            < e.no_large_errors.threshold
        )
        fig = plots.plot_matches(
            r,
            gts[lab],
            tolerance=st.tol,
            accepted=acc,
            correct=e.correct,
            title=f"{lab} ({name})",
        )
        rep.figure(
            fig,
            f"matches_{i}",
            f"{lab}: matches over the ground truth (cf. paper Figs. 4 and 8), accepted at the "
            "threshold of the maximum recall without large errors; grey dots are rejected.",
        )
        fig = plots.plot_difference_matrix(
            r.difference, r.normalised, r, accepted=acc, title=f"{lab} ({name})"
        )
        rep.figure(
            fig,
            f"matrix_{i}",
            f"{lab}: raw and normalised difference matrices with the matches (filled = accepted).",
        )
        ex = _example_pairs(r, e, pairs)
        if ex:
            q = loaded[i][1]
            fig = plots.plot_frame_pairs(
                q.frames,
                ref.frames,
                [(a, b) for a, b, _ in ex],
                p,
                labels=[c for _, _, c in ex],
                title=f"{lab}: matched frames",
            )
            rep.figure(
                fig,
                f"pairs_{i}",
                f"{lab}: query frames and their matched reference "
                "frames, with the patch-normalised versions (cf. paper "
                "Figs. 6-7).",
            )
    _definitions(rep, st)
    rep.browser([(lab, results[lab], ref, q, gts[lab])
                 for (lab, q) in zip(results, [q for _, q in loaded])], st)
    res = _meta("daynight", cmd, py, st, t0)
    res.update({"inputs": inputs, "params": p.to_dict(), "protocol": protocol, "runs": runs})
    return rep.write(res)


def _conditions(conditions: Mapping[str, str] | Sequence[str] | None) -> dict[str, str]:
    if conditions is None:
        return {"query": "real"}
    if isinstance(conditions, Mapping):
        out = {str(k): str(v) for k, v in conditions.items()}
    else:
        out = {}
        for c in conditions:
            lab, sep, spec = str(c).partition("=")
            if not sep:
                lab, spec = str(c), str(c)
            out[lab.strip()] = spec.strip()
    if not out:
        raise UsageError("conditions: expected at least one condition")
    for spec in out.values():
        parse_chain(spec)
    return out


def _render_two(
    study: str,
    reference: str,
    query: str | None,
    out: Any,
    opts: dict[str, Any],
    defaults: dict[str, Any],
    command: str | None,
) -> tuple[str, str]:
    """Renders studies that take --reference/--query options rather than positionals."""
    opts = dict(opts)
    opts.pop("query", None)
    ordered = {"reference": reference, "query": query, "out": os.fspath(out)}
    ordered.update(opts)
    ordered["overrides"] = dict(opts.get("overrides") or {})
    return _render(study, [], ordered, defaults, command)


# ---------------------------------------------------------------------------------------
# Frame-matching analysis (Section V.E)
# ---------------------------------------------------------------------------------------

_RANKS_DEFAULTS: dict[str, Any] = {"reference_sim": "real", "query_sim": "real", "bins": 50, "pairs": 4}


def ranks(
    reference: str | os.PathLike,
    query: str | os.PathLike | None,
    out: str | os.PathLike,
    *,
    reference_sim: str = "real",
    query_sim: str = "real",
    bins: int = 50,
    pairs: int = 4,
    command: str | None = None,
    **settings: Any,
) -> dict[str, Any]:
    """The frame-matching analysis of the paper's Section V.E: for every query, the rank of
    its true reference among all references by single-image difference under four
    conditions (raw grey SAD, patch-normalised SAD, each with and without the neighbourhood
    normalisation; see :func:`seqslam_rs.evaluate.frame_matching_analysis`), with
    histograms (Fig. 9), cumulative match-rank curves (Fig. 10) and % correct at rank 1 and
    within the top 10/20/50% of the references. ``tolerance`` frames count as the truth.
    """
    t0 = time.perf_counter()
    st = _settings(settings)
    reference = _src(reference)
    query = reference if query is None else _src(query)
    if int(bins) < 1:
        raise UsageError(f"bins: expected an integer >= 1, got {bins!r}")
    opts = {
        "reference_sim": reference_sim,
        "query_sim": query_sim,
        "bins": bins,
        "pairs": pairs,
        **{f.name: getattr(st, f.name) for f in fields(Settings)},
    }
    cmd, py = _render_two("ranks", reference, query, out, opts, _RANKS_DEFAULTS, command)
    p = st.params
    loader = _Loader(st)
    ref = loader.load(reference, reference_sim, "reference")
    qry = loader.load(query, query_sim, "query")
    gt = _truth(st, loader, ref, qry)
    name = st.name or _dataset_name(st, reference)
    fm = ev.frame_matching_analysis(ref.frames, qry.frames, gt, params=p, tolerance=int(st.tol))
    rep = _Report(out, "ranks", f"Frame-matching analysis (paper Section V.E): {name}")
    _header(
        rep,
        "ranks",
        cmd,
        py,
        "For every query, the rank of its true reference among all references by "
        "single-image difference, under four conditions.",
    )
    protocol = _protocol(
        rep,
        [
            ("ranked", f"each query against all {len(ref)} references, single images",
             "all templates, single images", True),
            ("conditions", "raw / patch-normalised SAD, without / with neighbourhood normalisation",
             "the same four (Figs. 9-10)", True),
            ("true reference", f"within {int(st.tol)} frames of a correct one"
             + (f" (within {st.radius:g} m)" if st.positions is not None else ""),
             "frames or metres", True),
        ],
    )
    rep.h("Inputs")
    inputs = _inputs(
        rep,
        [("reference", ref), ("query", qry)],
        _truth_desc(st),
    )
    rep.p(
        "Conditions: **raw** = SAD of the raw grey frames as float32 / 255 (mean absolute grey "
        "difference per pixel, full scale = 1); **patch** = SAD of float32 patch-normalised "
        f"templates (P = {fm.params.patch_size}, mean absolute z difference per pixel); "
        f"**+ neighbourhood** = after the local neighbourhood normalisation (R_window = "
        f"{fm.params.r_window}, `{fm.params.enhance}`). Rank 1 = the most similar reference is "
        f"correct (within {int(st.tol)} frames); ties count in the query's favour."
    )
    rep.h("Results")
    n = len(ref)
    rows = []
    for c, label in ev.RANK_CONDITIONS.items():
        s = fm.summary[c]
        rows.append(
            [label, s["n_queries"], _fmt(s["pct_rank1"], 1)]
            + [_fmt(v, 1) for v in s["pct_within"].values()]
            + [_fmt(s["median_rank"], 1), _fmt(s["mean_rank"], 1)]
        )
    fr = list(fm.summary["raw"]["pct_within"])
    rep.table(
        ["condition", "queries", "% rank 1"]
        + [f"% within top {f}" for f in fr]
        + ["median rank", "mean rank"],
        rows,
        "ranks",
        f"Rank of the true reference among {n} references.",
    )
    from . import plots

    rep.figure(
        plots.plot_rank_histograms(fm, n, bins=bins, title=f"Rank histograms ({name})"),
        "rank_histograms",
        "Histograms of the rank of the true reference (cf. paper Fig. 9).",
    )
    rep.figure(
        plots.plot_cumulative_ranks(fm, n, title=f"Cumulative match rank ({name})"),
        "cumulative_ranks",
        "Cumulative match-rank curves (cf. paper Fig. 10).",
    )
    rep.figure(
        plots.plot_cumulative_ranks(
            fm, n, percent_of_references=False, log=True, title=f"Cumulative match rank, log scale ({name})"
        ),
        "cumulative_ranks_log",
        "The same curves against the rank, log scale.",
    )
    q_truth = np.flatnonzero(fm.ranks["raw"] > 0)
    if pairs > 0 and q_truth.size:
        qs = q_truth[np.linspace(0, q_truth.size - 1, min(pairs, q_truth.size)).round().astype(int)]
        prs, labs = [], []
        for qq in np.unique(qs):
            prs.append((int(qq), int(gt.references[qq][0])))
            labs.append(f"(rank {fm.ranks['patch'][qq]} patch, {fm.ranks['raw'][qq]} raw)")
        fig = plots.plot_frame_pairs(
            qry.frames, ref.frames, prs, p, labels=labs, title="queries and their true references"
        )
        rep.figure(
            fig,
            "pairs",
            "Queries and their true reference frames, raw and patch-normalised (cf. paper Figs. 6-7).",
        )
    rep.h("Definitions")
    rep.p(f"- Within the top f%: rank <= f x {n}.\n- Queries without ground truth are left out.")
    res = _meta("ranks", cmd, py, st, t0)
    res.update({"inputs": inputs, "params": fm.params.to_dict(), "protocol": protocol,
                "analysis": fm.to_dict(bins)})
    cum = {}
    for c, r in fm.ranks.items():
        rk, frac = ev.cumulative_ranks(r, n)
        pts = np.unique(np.r_[np.geomspace(1, n, 60).round().astype(int), n])
        cum[c] = {"rank": pts.tolist(), "fraction": frac[pts - 1].tolist()}
    res["cumulative"] = cum
    return rep.write(res)


# ---------------------------------------------------------------------------------------
# Parameter sweep
# ---------------------------------------------------------------------------------------

_SWEEP_DEFAULTS: dict[str, Any] = {
    "param": None,
    "values": None,
    "reference_sim": "real",
    "query_sim": "real",
}


def sweep(
    reference: str | os.PathLike,
    query: str | os.PathLike | None,
    out: str | os.PathLike,
    *,
    param: str,
    values: Sequence[Any],
    reference_sim: str = "real",
    query_sim: str = "real",
    command: str | None = None,
    **settings: Any,
) -> dict[str, Any]:
    """One parameter over a list of values: AUC, recall at 100% precision, the max recall
    without large errors and its errors, against the value.

    ``param`` is any :class:`Params` field or ``"size"`` (values ``"64x32"`` or
    ``(64, 32)``: frames are reloaded at each size). Only what changes is recomputed:
    search parameters (``ds``, ``vmin``, ...) reuse one normalised matrix
    (``keep_matrices=True``, then :func:`seqslam_rs.search` per value), ``r_window``,
    ``enhance`` and ``eps`` reuse one difference matrix.
    """
    t0 = time.perf_counter()
    st = _settings(settings)
    reference = _src(reference)
    query = reference if query is None else _src(query)
    if param != "size" and param not in _FIELD_TYPES:
        raise UsageError(f"param: expected 'size' or a Params field {sorted(_FIELD_TYPES)}, got {param!r}")
    if not values:
        raise UsageError("values: expected at least one value")
    if param == "size":
        vals: list[Any] = [parse_size(v) for v in values]
    else:
        vals = [_field_value(param, v) for v in values]
    opts = {
        "param": param,
        "values": [f"{v[0]}x{v[1]}" for v in vals] if param == "size" else list(vals),
        "reference_sim": reference_sim,
        "query_sim": query_sim,
        **{f.name: getattr(st, f.name) for f in fields(Settings)},
    }
    cmd, py = _render_two("sweep", reference, query, out, opts, _SWEEP_DEFAULTS, command)
    base = st.params
    name = st.name or _dataset_name(st, reference)
    stage = (
        "size"
        if param == "size"
        else "templates"
        if param in _TEMPLATE_FIELDS
        else "enhance"
        if param in _ENHANCE_FIELDS
        else "search"
    )
    runs = []
    evals: dict[str, ev.Evaluation] = {}
    pages: list[tuple[str, MatchResult, Any, Any, Any]] = []
    labels = [f"{v[0]}x{v[1]}" if param == "size" else _num_str(v) for v in vals]
    cache: dict[tuple[int, int], tuple[_Loader, _Loaded, _Loaded, gtm.GroundTruth]] = {}
    mats: dict[str, np.ndarray] = {}
    loaded_inputs: list[tuple[str, _Loaded]] = []
    gt_first = None
    for lab, v in tqdm(list(zip(labels, vals, strict=True)), desc=f"sweep {param}", disable=not st.progress):
        if param == "size":
            sst = dataclasses.replace(st, size=v)
            p = base
        else:
            sst = st
            try:
                p = base.replace(**{param: v})
            except (ValueError, TypeError) as exc:
                raise UsageError(f"{param}={v!r}: {exc}") from None
        key = sst.size
        if key not in cache:
            loader = _Loader(sst)
            ref = loader.load(reference, reference_sim, "reference")
            qry = loader.load(query, query_sim, "query")
            cache[key] = (loader, ref, qry, _truth(sst, loader, ref, qry))
        loader, ref, qry, gt = cache[key]
        if gt_first is None:
            gt_first = gt
            loaded_inputs = [("reference", ref), ("query", qry)]
        t1 = time.perf_counter()
        if stage == "search":
            if "normalised" not in mats:
                r0 = match(ref.frames, qry.frames, params=base, keep_matrices=True)
                assert r0.normalised is not None and r0.difference is not None
                mats["normalised"] = np.ascontiguousarray(r0.normalised)
                mats["difference"] = r0.difference
            r = search(mats["normalised"], p)
            r.difference, r.normalised = mats["difference"], mats["normalised"]
        elif stage == "enhance":
            if "difference" not in mats:
                tr, tq = patch_normalise(ref.frames, base), patch_normalise(qry.frames, base)
                mats["difference"] = difference_matrix(tr, tq, base)
            nm = normalise_neighbourhood(mats["difference"], p)
            r = search(nm, p)
            r.difference, r.normalised = mats["difference"], nm
        else:
            r = match(ref.frames, qry.frames, params=p, keep_matrices=bool(st.ks))
        secs = time.perf_counter() - t1
        pages.append((str(lab), r, ref, qry, gt))
        e = _evaluate(r, gt, st)
        evals[lab] = e
        runs.append(
            {
                "value": lab if param == "size" else v,
                "seconds": secs,
                "params": p.to_dict(),
                "size": list(sst.size),
                "evaluation": _eval_json(e),
            }
        )
    rep = _Report(out, "sweep", f"Parameter sweep: {param}, {name}")
    _header(
        rep,
        "sweep",
        cmd,
        py,
        f"SeqSLAM with `{param}` swept over {', '.join(labels)}; everything else fixed.",
    )
    rep.h("Inputs")
    assert gt_first is not None
    inputs = _inputs(
        rep,
        loaded_inputs,
        _truth_desc(st),
    )
    _params_table(rep, {"base": base})
    reuse = {
        "search": "one normalised matrix (match with keep_matrices=True), then `seqslam_rs.search` per value",
        "enhance": "one difference matrix, then `normalise_neighbourhood` and `search` per value",
        "templates": "the frames, loaded once; the whole pipeline per value",
        "size": "nothing: the frames are reloaded at each size",
    }[stage]
    rep.p(
        f"Reused across values: {reuse}. *seconds* is the computation time of each value (the "
        "first value's includes computing what is reused; loading frames is not included)."
    )
    rep.h("Results")
    metres = st.metres_per_frame is not None or st.positions is not None
    rows = [
        [lab] + _eval_row(e, True, st.ks) + [_fmt(run["seconds"], 3)]
        for (lab, e), run in zip(evals.items(), runs, strict=True)
    ]
    rep.table([param] + _eval_headers(metres, st.ks) + ["seconds"], rows, "sweep")
    from . import plots

    numeric = param != "size" and all(isinstance(v, (int, float)) for v in vals)
    xs = vals if numeric else labels
    panels: dict[str, dict[str, list[Any]]] = {
        "AUC / recall": {
            "AUC": [e.auc for e in evals.values()],
            "recall@100%P": [e.recall_at_100p.recall for e in evals.values()],
            "max recall w/o large errors": [e.no_large_errors.recall for e in evals.values()],
            "best F1": [e.best_f1.f1 for e in evals.values()],
        },
        "error at that point (frames)": {
            "mean error": [e.no_large_errors.mean_error for e in evals.values()],
            "max error": [e.no_large_errors.max_error for e in evals.values()],
        },
    }
    rep.figure(
        plots.plot_sweep(xs, panels, xlabel=param, title=f"Sweep of {param} ({name})"),
        "sweep",
        f"AUC, recall and error against {param}.",
    )
    rep.figure(
        plots.plot_pr_curves(
            {f"{param}={k}": e.curve for k, e in evals.items()}, title=f"PR curves, {param} sweep ({name})"
        ),
        "pr_curves",
        "Precision-recall for every value.",
    )
    _definitions(rep, st)
    rep.browser(pages, st)
    res = _meta("sweep", cmd, py, st, t0)
    res.update(
        {"inputs": inputs, "param": param, "stage": stage, "base_params": base.to_dict(), "runs": runs}
    )
    return rep.write(res)


# ---------------------------------------------------------------------------------------
# Compare presets / parameter sets
# ---------------------------------------------------------------------------------------

_CMP_DEFAULTS: dict[str, Any] = {"configs": None, "reference_sim": "real", "query_sim": "real"}


def compare(
    reference: str | os.PathLike,
    query: str | os.PathLike | None,
    out: str | os.PathLike,
    *,
    configs: Mapping[str, str | Params] | Sequence[str | Params] = ("paper", "openseqslam"),
    reference_sim: str = "real",
    query_sim: str = "real",
    command: str | None = None,
    **settings: Any,
) -> dict[str, Any]:
    """Several presets or parameter sets on the same data in one report.

    ``configs``: ``{label: spec}`` or a list of specs ``"[LABEL=]PRESET[,KEY=VALUE...]"``
    (see :func:`parse_config`) or :class:`Params`. ``overrides`` (``--set``) apply to every
    configuration on top of its own; ``preset`` is not used. Each configuration is evaluated
    on its own criterion's statistic unless ``statistic`` is given.
    """
    t0 = time.perf_counter()
    st = _settings(settings)
    reference = _src(reference)
    query = reference if query is None else _src(query)
    items: list[tuple[str | None, str | Params]]
    if isinstance(configs, Mapping):
        items = [(str(k), v) for k, v in configs.items()]
    else:
        items = [(None, c) for c in configs]
    if not items:
        raise UsageError("configs: expected at least one configuration")
    cfgs: dict[str, tuple[Params, str]] = {}
    for lab, spec in items:
        label, prm, text = parse_config(spec, lab)
        if st.overrides:
            try:
                prm = prm.replace(**st.overrides)
            except (ValueError, TypeError) as exc:
                raise UsageError(str(exc)) from None
        if label in cfgs:
            raise UsageError(f"configs: duplicate label {label!r}")
        cfgs[label] = (prm, text)
    opts = {
        "configs": {k: t for k, (_, t) in cfgs.items()},
        "reference_sim": reference_sim,
        "query_sim": query_sim,
        **{f.name: getattr(st, f.name) for f in fields(Settings)},
    }
    opts.pop("preset")
    cmd, py = _render_two("compare", reference, query, out, opts, _CMP_DEFAULTS, command)
    loader = _Loader(st)
    ref = loader.load(reference, reference_sim, "reference")
    qry = loader.load(query, query_sim, "query")
    gt = _truth(st, loader, ref, qry)
    name = st.name or _dataset_name(st, reference)
    evals: dict[str, ev.Evaluation] = {}
    results: dict[str, MatchResult] = {}
    runs = []
    for lab, (prm, text) in tqdm(list(cfgs.items()), desc="configs", disable=not st.progress):
        r, secs = _match(ref.frames, qry.frames, prm, bool(st.ks))
        e = _evaluate(r, gt, st)
        evals[lab], results[lab] = e, r
        runs.append(
            {
                "label": lab,
                "spec": text,
                "params": prm.to_dict(),
                "match_seconds": secs,
                "evaluation": _eval_json(e),
            }
        )
    rep = _Report(out, "compare", f"Comparison of parameter sets: {name}")
    _header(rep, "compare", cmd, py, "Several presets or parameter sets on the same data.")
    rep.h("Inputs")
    inputs = _inputs(
        rep,
        [("reference", ref), ("query", qry)],
        _truth_desc(st),
    )
    rep.table(
        ["label", "specification", "PR statistic"],
        [[k, f"`{t}`", evals[k].statistic] for k, (_, t) in cfgs.items()],
    )
    _params_table(rep, {k: p for k, (p, _) in cfgs.items()})
    rep.h("Results")
    metres = st.metres_per_frame is not None or st.positions is not None
    rows = [
        [lab] + _eval_row(e, True, st.ks) + [_fmt(run["match_seconds"], 3)]
        for (lab, e), run in zip(evals.items(), runs, strict=True)
    ]
    rep.table(["configuration"] + _eval_headers(metres, st.ks) + ["match seconds"], rows, "compare")
    from . import plots

    rep.figure(
        plots.plot_pr_curves(
            {k: e.curve for k, e in evals.items()},
            points={k: e.recall_at_100p for k, e in evals.items()},
            title=f"Precision-recall ({name})",
        ),
        "pr_curves",
        "Precision-recall per configuration (dots: recall at 100% "
        "precision). Note that the curves sweep each configuration's own "
        "statistic.",
    )
    for i, (lab, r) in enumerate(results.items()):
        e = evals[lab]
        stat = np.nan_to_num(np.asarray(getattr(r, e.statistic), dtype=float), nan=np.inf)
        acc = (np.asarray(r.reference_index) >= 0) & (stat < e.no_large_errors.threshold)
        rep.figure(
            plots.plot_matches(
                r, gt, tolerance=st.tol, accepted=acc, correct=e.correct, title=f"{lab} ({name})"
            ),
            f"matches_{i}",
            f"{lab}: matches over the ground truth at the max-recall-without-large-errors threshold.",
        )
    _definitions(rep, st)
    rep.browser([(lab, results[lab], ref, qry, gt) for lab in results], st)
    res = _meta("compare", cmd, py, st, t0)
    res.update({"inputs": inputs, "runs": runs})
    return rep.write(res)


# ---------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------


def _add_common(p: argparse.ArgumentParser, sources: bool = True) -> None:
    if sources:
        p.add_argument("--reference", required=True, help="reference folder, glob or video")
        p.add_argument("--query", default=None, help="query folder, glob or video (default: the reference)")
    p.add_argument("--out", "-o", required=True, help="output folder (created)")
    g = p.add_argument_group("common options")
    g.add_argument("--size", default="64x32", help="frame size WIDTHxHEIGHT (default 64x32)")
    g.add_argument("--every", type=int, default=None,
                   help="keep every N-th frame (default 1; blur: the --reference-fps spacing)")
    g.add_argument("--preset", default="paper", choices=sorted(PRESETS))
    g.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a Params field (repeatable), e.g. --set ds=20",
    )
    g.add_argument("--truth", default="aligned", help="'aligned' (default) or a ground-truth .csv/.npy file")
    g.add_argument("--one-based", action="store_true", help="the truth file is 1-based")
    g.add_argument(
        "--tolerance",
        type=float,
        default=None,
        help=f"a match is correct within this many frames (default {ev.DEFAULT_TOLERANCE}, "
        "0 with --gt-positions)",
    )
    g.add_argument(
        "--large-error",
        type=float,
        default=None,
        help="errors above this many frames are large (default: the tolerance)",
    )
    g.add_argument(
        "--large-error-m",
        type=float,
        default=None,
        help="errors above this many metres are large (needs metres: --gt-positions, "
        "--metres-per-frame or blur's --speed)",
    )
    g.add_argument(
        "--gt-positions",
        dest="positions",
        nargs=2,
        default=None,
        metavar=("REF_FILE", "QUERY_FILE"),
        help="ground truth from the positions of every source frame (KITTI poses, GPS or x,y "
        "CSV; for blur give the video's file twice): references within --radius are correct",
    )
    g.add_argument("--positions-format", default="auto", choices=FORMATS,
                   help="format of the --gt-positions files (default: detected)")
    g.add_argument("--radius", type=float, default=25.0,
                   help="metres, with --gt-positions (default 25)")
    g.add_argument(
        "--denominator",
        default="with_truth",
        choices=ev.DENOMINATORS,
        help="recall denominator (default with_truth)",
    )
    g.add_argument(
        "--statistic",
        default=None,
        choices=ev.STATISTICS,
        help="statistic swept for PR (default: the criterion)",
    )
    g.add_argument(
        "--position",
        default="centre",
        choices=ev.POSITIONS,
        help="where the error is measured (default centre of the sequence)",
    )
    g.add_argument(
        "--metres-per-frame",
        type=float,
        default=None,
        help="mean reference frame spacing, for errors in metres",
    )
    g.add_argument(
        "--ks", type=int, nargs="*", default=[1, 5, 10], help="K of recall@K (default 1 5 10; none to skip)"
    )
    g.add_argument("--effects-size", default=None, help="working size WxH of the effects")
    g.add_argument(
        "--truth-at",
        default="centre",
        choices=("centre", "end"),
        help="truth of a long exposure at its centre (default) or end",
    )
    g.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    g.add_argument("--name", default=None, help="dataset name for the titles")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="seqslam-rs study",
        description="Run one of the paper's studies and write a report folder.",
    )
    sub = parser.add_subparsers(dest="study", required=True, metavar="STUDY")
    p = sub.add_parser("blur", help="Study 1: simulated long exposures of a dense video")
    p.add_argument("video", help="a dense video file")
    p.add_argument("--exposures-ms", type=float, nargs="+", default=list(PAPER_EXPOSURES_MS),
                   help="simulated exposures (default the paper's: 132 250 500 1000 2000 5000 10000)")
    p.add_argument("--reference-fps", type=float, default=None,
                   help="reference frames per second of video (default 1, the paper's; not with --every)")
    p.add_argument("--speed", type=float, default=None, help="speed in m/s (errors in metres)")
    p.add_argument("--fps", type=float, default=None, help="video frame rate (default: the file's)")
    _add_common(p, sources=False)
    p = sub.add_parser("daynight", help="Studies 2-4: real and simulated day/night traverses")
    p.add_argument(
        "--condition",
        dest="conditions",
        action="append",
        default=None,
        metavar="LABEL=CHAIN",
        help="a query condition (repeatable; default real)",
    )
    p.add_argument("--reference-sim", default="real", metavar="CHAIN")
    p.add_argument("--pairs", type=int, default=4, help="example frame pairs per condition")
    _add_common(p)
    p = sub.add_parser("ranks", help="frame-matching analysis of Section V.E")
    p.add_argument("--reference-sim", default="real", metavar="CHAIN")
    p.add_argument("--query-sim", default="real", metavar="CHAIN")
    p.add_argument("--bins", type=int, default=50)
    p.add_argument("--pairs", type=int, default=4)
    _add_common(p)
    p = sub.add_parser("sweep", help="one parameter over a list of values")
    p.add_argument("--param", required=True, help="a Params field or 'size'")
    p.add_argument("--values", required=True, nargs="+")
    p.add_argument("--reference-sim", default="real", metavar="CHAIN")
    p.add_argument("--query-sim", default="real", metavar="CHAIN")
    _add_common(p)
    p = sub.add_parser("compare", help="several presets or parameter sets")
    p.add_argument(
        "--config",
        dest="configs",
        action="append",
        default=None,
        metavar="[LABEL=]PRESET[,KEY=VALUE...]",
        help="a configuration (repeatable; default paper and openseqslam)",
    )
    p.add_argument("--reference-sim", default="real", metavar="CHAIN")
    p.add_argument("--query-sim", default="real", metavar="CHAIN")
    _add_common(p)
    return parser


_SETTING_NAMES = [f.name for f in fields(Settings)]


def main(argv: Sequence[str] | None = None) -> int:
    """``seqslam-rs study NAME ...``: runs a study; returns 0 (done), 1 (failure while
    processing) or 2 (bad usage: invalid options or parameters, missing inputs). ``argv``
    is everything after ``study``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse: 2 on bad usage, 0 for --help
        return int(e.code) if isinstance(e.code, int) else 2
    kw = dict(vars(args))
    study = kw.pop("study")
    command = shlex.join(["python", "-m", "seqslam_rs", "study", *argv])
    try:
        common = {k: kw.pop(k) for k in _SETTING_NAMES if k in kw}
        common["ks"] = tuple(common.get("ks") or ())
        if common.get("every") is None:  # not given: the study's default spacing
            common.pop("every", None)
        if study == "blur":
            blur(kw.pop("video"), kw.pop("out"), command=command, **kw, **common)
        elif study == "daynight":
            daynight(kw.pop("reference"), kw.pop("query"), kw.pop("out"), command=command, **kw, **common)
        elif study == "ranks":
            ranks(kw.pop("reference"), kw.pop("query"), kw.pop("out"), command=command, **kw, **common)
        elif study == "sweep":
            sweep(kw.pop("reference"), kw.pop("query"), kw.pop("out"), command=command, **kw, **common)
        else:
            common.pop("preset", None)
            if kw.get("configs") is None:
                kw.pop("configs")
            compare(kw.pop("reference"), kw.pop("query"), kw.pop("out"), command=command, **kw, **common)
    except (UsageError, FileNotFoundError) as e:  # missing inputs are bad usage, as in the CLI
        print(f"seqslam-rs study {study}: error: {e}", file=sys.stderr)
        return 2
    except (ValueError, OSError, RuntimeError, TypeError) as e:
        print(f"seqslam-rs study {study}: failed: {e}", file=sys.stderr)
        return 1
    print(f"wrote {os.path.join(args.out, 'report.md')}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
