"""The one validated parameter type of seqslam_rs, its presets and its TOML round trip."""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

from . import _core
from .errors import InvalidParameter, PerformanceWarning, UsageError

__all__ = ["Params", "PRESETS", "MAX_THREADS", "MAX_INT", "MAX_FRAME_PIXELS", "DEFAULT_CANDIDATES",
           "CANDIDATES_PAY_FROM", "warn_slow_candidates",
           "check_int", "parse_frame_size", "resolve_threads", "resolve_simd"]

#: Most worker threads accepted (each stage spawns up to this many OS threads).
MAX_THREADS = 1024
#: Largest integer parameter accepted (the core counts in 64-bit integers).
MAX_INT = 2**62
#: Longest sequence accepted, query frames (the core's limit).
MAX_DS = 100_000
#: Widest normalisation neighbourhood accepted (each cell costs O(r_window)).
MAX_R_WINDOW = 1000
#: Most candidates per query accepted (the core's limit).
MAX_CANDIDATES: int = _core.MAX_CANDIDATES
#: The ``K`` of ``--candidates`` given without a value: a K of the measured curve whose recall
#: is within 0.01 of the exhaustive search on both Nordland summer -> winter and the
#: synthetic route, with a margin (K = 10 is at +0.0098 on Nordland; docs/candidates.md,
#: ``python benches/candidates.py``).
DEFAULT_CANDIDATES = 20
#: References from which the candidate search at :data:`DEFAULT_CANDIDATES` is faster than
#: the exhaustive search: its coarse row costs a fixed share of the exhaustive cost per
#: reference, its exact cells a fixed cost per query, so it pays from some map size on
#: (measured on random templates of both front ends' lengths; docs/candidates.md, ``python
#: benches/candidates.py``).
CANDIDATES_PAY_FROM = 10_000
#: Largest HOG cell and block side accepted (the core's limit).
MAX_HOG_SIDE: int = _core.MAX_HOG_SIDE
#: Most HOG orientation bins accepted (the core's limit: one per degree).
MAX_HOG_BINS: int = _core.MAX_HOG_BINS
#: Largest frame size accepted by :func:`parse_frame_size`, pixels (SeqSLAM compares tiny
#: frames; this bounds the memory a typo such as 64000x32 would take).
MAX_FRAME_PIXELS = 1 << 20
#: Smallest ``eps``: a constant window gives ``0 / eps``, which must stay 0 in float32.
MIN_EPS = 1e-30

#: The names of every named parameter, from the core's own enums (one definition).
_CHOICES: dict[str, tuple[str, ...]] = {name: tuple(names) for name, names in _core.choices()}
# How the lateral shifts are chosen is decided above the core (matching.py runs one search
# per shift for "traverse"), so its choices are the Python layer's.
_CHOICES["shift_rule"] = ("cell", "traverse")


@dataclass(frozen=True)
class Params:
    """Every parameter of SeqSLAM, validated on construction
    (:class:`~seqslam_rs.errors.InvalidParameter`, a ``ValueError``, naming the field).

    The defaults are the ``paper`` preset (Milford, Turner and Corke, ICRA 2013, Table II).
    The exact meaning of every field is defined in ``docs/algorithm.md``.

    Attributes:
        features: the front end that makes templates of frames: ``"patch"`` (the paper's
            patch normalisation, ``patch_size``/``patch_mode``; ``D = H*W`` values) or
            ``"hog"`` (histograms of oriented gradients of uint8 frames, ``hog_cell``,
            ``hog_bins``, ``hog_block``; docs/algorithm.md, section 1b) or ``"patch+hog"``
            (both, of uint8 frames of exactly ``hog_size``: a template is the patch template
            followed by the HOG template, each part is matched on its own and, per query,
            the result with the lower score is kept; :meth:`parts`, section 1c).
        hog_cell: side of a HOG cell, pixels (1 ..= 1024).
        hog_bins: unsigned orientation bins over 0..180 degrees (1 ..= 180).
        hog_block: side of a HOG block, cells (1 ..= 1024); blocks step by one cell, so a
            template has ``(H//cell - block + 1) (W//cell - block + 1) block^2 bins`` values.
        hog_size: ``"WxH"``, pixels: the size frames are resized to when they are loaded
            from files (folders, videos) with ``features="hog"`` or ``"patch+hog"``, or with
            any front end and ``max_shift > 0``, and no size is given; arrays are used at
            their own size (``"patch+hog"`` and ``max_shift > 0``: templates are of this size).
        max_shift: largest lateral shift compared, pixels of the frame the front end works
            on (0 = none, the default). Each (reference, query) difference is then the lowest,
            over horizontal shifts of whole patches (``patch_size`` px) or whole HOG block
            columns (``hog_cell`` px) up to ``max_shift`` each way, of the mean absolute
            difference over the part of the two templates that overlaps after the shift;
            templates are laid out column-major for it. For a route driven on another line
            (the other side of a path); needs ``sad_scale="pixel"``; docs/algorithm.md,
            section 2c.
        shift_rule: how the shifts of ``max_shift`` are chosen: ``"cell"`` (the default)
            per (reference, query) cell, the lowest difference over the shifts as above;
            ``"traverse"`` one shift for the whole query traverse, as a camera driven on
            another line is shifted: the whole match runs once per shift (``shift_step``, no
            penalty), and the shift whose result has the lowest median score over the
            queries wins, the first tried on ties (0, -1, +1, ... steps; ``match``, ``match_templates``,
            ``distributed.match``; not online; docs/algorithm.md, section 2c). With
            ``max_shift=0`` both rules are the unshifted search.
        shift_step: ``None`` (the default) compares every shift up to ``max_shift``; an
            integer ``s`` only the shift of ``s`` steps (patches or HOG block columns; a
            front end with fewer steps its largest of that sign), for a camera whose
            sideways offset is known (``max_shift > 0``). ``shift_rule="traverse"`` runs one
            search per step this way.
        shift_penalty: the cost of a shift: a shift of ``s`` steps (patches or HOG block
            columns) multiplies its overlap's mean difference by ``1 + shift_penalty |s|``
            before the minimum (>= 0; 0 = none), so that a shift must be worth it: where
            templates are mostly noise, the lowest of several noisy comparisons would
            otherwise favour wrong places.
        patch_size: side P of the square patches of the patch normalisation, pixels.
        patch_mode: ``"paper"`` (population std, flat patch -> 0, remainder strip as a
            smaller patch) or ``"openseqslam"`` (sample std, ``127 + round(z)``, flat -> 0,
            remainder strip untouched).
        template_dtype: ``"uint8"`` (paper z-scores quantised as ``round(16 z) + 128``, SAD
            by vpsadbw) or ``"float32"`` (exact z-scores).
        sad_scale: ``"pixel"`` (mean absolute difference per pixel in z units, eq. 1) or
            ``"reference"`` (OpenSeqSLAM's division by the number of reference images).
        r_window: R_window, the neighbourhood of the local normalisation: reference rows
            ``i - r_window//2 ..= i + r_window//2`` (11 rows for 10), clipped at the ends;
            at most :data:`MAX_R_WINDOW`.
        enhance: ``"paper"`` (population std + ``eps``) or ``"openseqslam"`` (sample std,
            constant window -> never matched, global min-shift).
        eps: added to the neighbourhood std in ``enhance="paper"`` (>= :data:`MIN_EPS`, so
            that a constant window gives 0, not NaN), and to the column std of ``q_window``.
        q_window: normalisation across queries after the neighbourhood normalisation: each
            cell becomes the z-score of its reference's values over the queries
            ``j - q_window//2 ..= j + q_window//2`` (clipped at the ends; 0 = off, the
            paper; at most :data:`MAX_R_WINDOW`; needs ``enhance="paper"``; offline only,
            since the window reaches ``q_window//2`` later frames).
        window: query frames of a sequence: ``"trailing"`` (the ``ds`` most recent, online),
            ``"centred"`` (``ds`` frames centred on the query) or ``"openseqslam"``
            (``ds`` forced even, ``ds + 1`` centred frames, index = start + ds/2).
        ds: sequence length in query frames (>= 2).
        ds_min: with the trailing window, the first queries of the traverse (fewer than
            ``ds`` frames so far) are matched along the ``L >= ds_min`` frames they have,
            scored ``sum / sqrt(L * ds)``; ``0`` = every sequence has ``ds`` frames (the paper).
        vmin, vmax, vstep: speed ratios searched, reference frames per query frame, before
            scaling by ``v_av`` (``openseqslam`` steps by ``1/ds`` and ignores ``vstep``).
        v_av: average speed ratio from the frame rates (see ``camera.velocity_ratio``).
        score: ``"mean"`` (the paper) or ``"sum"`` (OpenSeqSLAM) of the cells along a trajectory.
        r_exclude: anchors within ``r_exclude//2`` of the best are excluded from the second
            best of the uniqueness ratio.
        criterion: ``"score"`` (match if ``score < threshold``, the paper's s_m),
            ``"ratio"`` (match if ``ratio <= threshold``, OpenSeqSLAM's test) or ``"z"``
            (match if the z-statistic :attr:`MatchResult.z` ``= score * sqrt(ds)`` is below
            ``threshold``: a threshold that keeps its meaning across ``ds``;
            docs/algorithm.md, section 5). ``seqslam_rs.evaluate.calibrate_threshold`` finds
            the threshold of a target precision on your own ground truth.
        threshold: s_m for ``criterion="score"`` (mean normalised difference), the z limit
            for ``"z"``, the ratio limit for ``"ratio"``. The paper gives no value; the
            default -1.2 was calibrated on Nordland summer->winter (precision 0.95 at recall
            0.65, docs/results.md: an in-sample figure).
        candidates: candidate search: ``None`` (the default) searches every anchor
            exhaustively; an integer ``K`` shortlists, per query, the ``K`` best anchors of a
            coarse sequence search (one value per 8 of a template, the middle velocity) and scores
            exactly only the anchors within 1 of them (an approximation: the match is the
            exhaustive one whenever the exhaustive best anchor is shortlisted; the ratio's
            second best is over the scored anchors). ``--candidates`` alone on the command
            line means :data:`DEFAULT_CANDIDATES`. Needs ``enhance="paper"``, ``q_window=0``
            and templates (not a matrix or descriptors); see docs/algorithm.md, section 10.
        n_threads: worker threads; ``None`` = ``$SEQSLAM_RS_THREADS`` or all cores.
        simd: ``"auto"`` (``$SEQSLAM_RS_SIMD`` or the best the CPU has), ``"scalar"``,
            ``"avx2"`` or ``"avx512"``.
    """

    features: str = "patch"
    hog_cell: int = 8
    hog_bins: int = 9
    hog_block: int = 2
    hog_size: str = "64x32"
    max_shift: int = 0
    shift_penalty: float = 0.0
    shift_rule: str = "cell"
    shift_step: int | None = None
    patch_size: int = 8
    patch_mode: str = "paper"
    template_dtype: str = "uint8"
    sad_scale: str = "pixel"
    r_window: int = 10
    enhance: str = "paper"
    eps: float = 1e-6
    q_window: int = 0
    window: str = "trailing"
    ds: int = 10
    ds_min: int = 0
    vmin: float = 0.84
    vmax: float = 1.19
    vstep: float = 0.04
    v_av: float = 1.0
    score: str = "mean"
    r_exclude: int = 10
    criterion: str = "score"
    threshold: float = -1.2
    candidates: int | None = None
    n_threads: int | None = None
    simd: str = "auto"

    def __post_init__(self) -> None:
        for name, options in _CHOICES.items():
            value = getattr(self, name)
            if value not in options:
                raise InvalidParameter(f"{name}: expected one of {list(options)}, got {value!r}")
        _int(self, "patch_size", 1)
        _int(self, "hog_cell", 1, MAX_HOG_SIDE)
        _int(self, "hog_bins", 1, MAX_HOG_BINS)
        _int(self, "hog_block", 1, MAX_HOG_SIDE)
        object.__setattr__(self, "hog_size", _frame_size_text(self.hog_size))
        _int(self, "max_shift", 0, MAX_FRAME_PIXELS)
        if self.shift_step is not None:
            _int(self, "shift_step", -MAX_FRAME_PIXELS, MAX_FRAME_PIXELS)
        _int(self, "r_window", 1, MAX_R_WINDOW)
        _int(self, "ds", 2, MAX_DS)
        _int(self, "q_window", 0, MAX_R_WINDOW)
        _int(self, "ds_min", 0, self.ds)
        if self.q_window and self.enhance != "paper":
            raise InvalidParameter(f"q_window: expected 0 with enhance={self.enhance!r} (it needs 'paper')")
        if 0 < self.ds_min < self.ds and self.window != "trailing":
            raise InvalidParameter(
                f"ds_min: expected 0 or ds with window={self.window!r} (it needs 'trailing')"
            )
        _int(self, "r_exclude", 0)
        if self.n_threads is not None:
            _int(self, "n_threads", 1, MAX_THREADS)
        if self.candidates is not None:
            _int(self, "candidates", 1, MAX_CANDIDATES)
        _num(self, "vmin", lo=0.0, strict=True)
        _num(self, "vmax", lo=self.vmin, strict=False, lo_name="vmin")
        _num(self, "vstep", lo=0.0, strict=True)
        _num(self, "v_av", lo=0.0, strict=True)
        _num(self, "eps", lo=MIN_EPS, strict=False)
        _num(self, "shift_penalty", lo=0.0, strict=False)
        _num(self, "threshold")
        if self.features != "hog" and self.patch_mode == "openseqslam" and self.template_dtype != "uint8":
            raise InvalidParameter("template_dtype: expected 'uint8' with patch_mode='openseqslam'")
        # Compiled by the core once (every check of its own, the trajectory set built and
        # bounded): a bad combination is an error at construction, and every call gets
        # the compiled parameters instead of parsing them again.
        object.__setattr__(self, "_compiled", _core.CompiledParams(self.to_core()))

    @property
    def compiled(self) -> _core.CompiledParams:
        """The parameters as the core compiled them at construction (passed to every core
        call)."""
        return self._compiled  # type: ignore[attr-defined]

    def __getstate__(self) -> dict[str, Any]:
        # The compiled form is not pickled (Dask ships Params): unpickling compiles again.
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def __setstate__(self, state: dict[str, Any]) -> None:
        for name, value in state.items():
            object.__setattr__(self, name, value)
        self.__post_init__()  # validates and compiles, as at construction

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> Params:
        """The named preset (``"paper"``, ``"openseqslam"`` or ``"robust"``) with ``overrides``
        applied."""
        if name not in PRESETS:
            raise InvalidParameter(f"preset: expected one of {sorted(PRESETS)}, got {name!r}")
        return dataclasses.replace(PRESETS[name], **_known(overrides, "override"))

    def replace(self, **changes: Any) -> Params:
        """A copy with ``changes`` applied (validated)."""
        return dataclasses.replace(self, **_known(changes, "override"))

    def to_dict(self) -> dict[str, Any]:
        """All fields as a plain dict (``n_threads``, ``candidates`` and ``shift_step`` omitted when ``None``,
        as TOML has no null)."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}

    @classmethod
    def from_dict(cls, data: dict[str, Any], base: Params | None = None) -> Params:
        """Parameters from a dict such as a parsed TOML file; unknown keys are an error.

        A ``preset`` key selects the base preset; the other keys override it.
        """
        data = dict(data)
        preset = data.pop("preset", None)
        start = cls.preset(preset) if preset is not None else (base or cls())
        return start.replace(**_known(data, "key"))

    def to_core(self) -> dict[str, Any]:
        """The dict the Rust core takes (everything but the execution settings, the
        loading size and ``shift_rule``, which the Python layer carries out)."""
        d = dataclasses.asdict(self)
        del d["n_threads"], d["simd"], d["hog_size"], d["shift_rule"]
        w, h = parse_frame_size(self.hog_size, "hog_size")
        d["patch_hog_frame"] = (h, w) if self.features == "patch+hog" else None
        d["shift_frame"] = (h, w) if self.max_shift > 0 else None
        return d

    @property
    def load_size(self) -> tuple[int, int]:
        """``(width, height)`` that frames loaded from files are resized to when no size is
        given: ``hog_size`` with ``features="hog"`` or ``"patch+hog"`` or ``max_shift > 0``,
        64x32 otherwise."""
        if self.features == "patch" and self.max_shift == 0:
            return (64, 32)
        return parse_frame_size(self.hog_size, "hog_size")

    def at_frame_size(self, height: int, width: int) -> Params:
        """These parameters for frames of ``height x width`` pixels: with
        ``features="patch+hog"`` or ``max_shift > 0``, whose templates depend on the frame
        size, ``hog_size`` becomes that size; otherwise ``self``."""
        sized = self.features == "patch+hog" or self.max_shift > 0
        if not sized or parse_frame_size(self.hog_size, "hog_size") == (width, height):
            return self
        return self.replace(hog_size=f"{width}x{height}")

    def parts(self) -> list[tuple[Params, slice]]:
        """The front ends matched on their own, each with the columns of a template it
        owns: ``[(self, slice(None))]``, or for ``features="patch+hog"`` the patch part
        (``features="patch"``, the first ``W*H`` values of ``hog_size``) and the HOG part
        (``features="hog"``, the rest), with every other setting the same."""
        if self.features != "patch+hog":
            return [(self, slice(None))]
        w, h = parse_frame_size(self.hog_size, "hog_size")
        return [(self.replace(features="patch"), slice(0, w * h)),
                (self.replace(features="hog"), slice(w * h, None))]

    def front_end(self) -> dict[str, Any]:
        """The front end and its settings, as recorded with templates (map files, reports):
        ``{"features": "patch", "patch_size", "patch_mode", "template_dtype"}`` or
        ``{"features": "hog", "hog_cell", "hog_bins", "hog_block", "template_dtype"}``, or
        for ``"patch+hog"`` both sets with ``hog_size``; with ``max_shift > 0`` also
        ``hog_size`` and ``"layout": "columns"`` (shifted templates are column-major grids of
        one frame size, whatever ``max_shift``)."""
        keys: tuple[str, ...] = {
            "patch": ("patch_size", "patch_mode"),
            "hog": ("hog_cell", "hog_bins", "hog_block"),
        }.get(self.features, ("patch_size", "patch_mode", "hog_cell", "hog_bins", "hog_block", "hog_size"))
        columns = self.max_shift > 0
        if columns:
            keys = tuple(dict.fromkeys(keys + ("hog_size",)))
        return {"features": self.features, **{k: getattr(self, k) for k in keys},
                "template_dtype": self.template_dtype, **({"layout": "columns"} if columns else {})}


def _known(values: dict[str, Any], what: str) -> dict[str, Any]:
    names = {f.name for f in fields(Params)}
    for key in values:
        if key not in names:
            raise InvalidParameter(f"{key}: unknown parameter {what}; expected one of {sorted(names)}")
    return values


def _frame_size_text(value: Any) -> str:
    """``hog_size`` as ``"WxH"`` (a string or a pair), else InvalidParameter."""
    try:
        w, h = parse_frame_size(value, "hog_size")
    except UsageError as e:
        raise InvalidParameter(str(e)) from None
    return f"{w}x{h}"


def parse_frame_size(value: str | Sequence[int], name: str = "size") -> tuple[int, int]:
    """``"64x32"`` (width x height, pixels) or ``(64, 32)`` -> ``(64, 32)``; a
    :class:`~seqslam_rs.errors.UsageError` naming ``name`` for anything else, a
    non-positive side or more than :data:`MAX_FRAME_PIXELS` pixels."""
    try:
        if isinstance(value, str):
            w, h = (int(p) for p in value.lower().replace("×", "x").split("x"))
        else:
            w, h = (int(v) for v in value)
    except (TypeError, ValueError):
        raise UsageError(f"{name}: expected WIDTHxHEIGHT in pixels such as 64x32, got {value!r}") from None
    if w < 1 or h < 1:
        raise UsageError(f"{name}: expected a positive width and height, got {value!r}")
    if w * h > MAX_FRAME_PIXELS:
        raise UsageError(f"{name}: expected at most {MAX_FRAME_PIXELS} pixels (SeqSLAM compares tiny "
                         f"frames, e.g. 64x32), got {value!r}")
    return (w, h)


def check_int(name: str, value: Any, lo: int, hi: int = MAX_INT) -> int:
    """``value`` as an ``int`` if it is an integer (Python or numpy, not bool) in
    ``lo ..= hi``, else ``ValueError`` naming ``name``."""
    # Values are cut in messages: a 300-digit integer is not worth printing whole.
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InvalidParameter(f"{name}: expected an integer >= {lo}, got {value!r:.60}")
    if value < lo:
        raise InvalidParameter(f"{name}: expected an integer >= {lo}, got {value!r:.60}")
    if value > hi:
        raise InvalidParameter(f"{name}: expected an integer <= {hi}, got {value!r:.60}")
    return int(value)


def _int(p: Params, name: str, lo: int, hi: int = MAX_INT) -> None:
    # Normalised to int: numpy integers are accepted, and the field holds a plain int.
    object.__setattr__(p, name, check_int(name, getattr(p, name), lo, hi))


def _num(
    p: Params,
    name: str,
    lo: float | None = None,
    strict: bool = False,
    lo_name: str | None = None,
) -> None:
    value = getattr(p, name)
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if ok:
        try:
            ok = math.isfinite(float(value))
        except OverflowError:  # an int beyond the float range
            ok = False
    if ok:
        value = float(value)
        object.__setattr__(p, name, value)
    if ok and lo is not None:
        ok = value > lo if strict else value >= lo
    if not ok:
        bound = "" if lo is None else f" {'>' if strict else '>='} {lo_name or lo}"
        raise InvalidParameter(f"{name}: expected a finite number{bound}, got {value!r:.60}")


PRESETS: dict[str, Params] = {
    # Milford, Turner and Corke 2013, Table II: P = 8, R_window = 10, V 0.84-1.19 step 0.04,
    # the trailing window of the online system, mean score, match if below s_m. Neither ds
    # nor s_m is fixed there: ds = 10 is OpenSeqSLAM's default, s_m = -1.2 our calibration.
    "paper": Params(),
    # OpenSeqSLAM (MATLAB, 2013) exactly as docs/algorithm.md and prior-art section 1 describe.
    "openseqslam": Params(
        patch_mode="openseqslam",
        template_dtype="uint8",
        sad_scale="reference",
        enhance="openseqslam",
        window="openseqslam",
        vmin=0.8,
        vmax=1.2,
        vstep=0.1,
        score="sum",
        criterion="ratio",
        threshold=0.9,
    ),
    # Beyond the paper: the normalisation across queries (21 queries), sequences of 20 frames
    # shortened to at least 10 at the start of the query traverse (docs/results/robust.md).
    # Offline only (q_window reaches 10 frames after each query). Its front end and its
    # threshold are the choice of the leave-one-dataset-out protocol of
    # docs/results/presets.md (`python docs/results/presets.py`): patch and HOG templates of
    # the same 64x32 frames, per query the part with the lower score (HOG alone fails on the
    # simulated dark-camera dash-cam, patch alone on Corridor's changes), compared under
    # lateral shifts of up to 8 px (max_shift, one patch / HOG block column each way) with
    # one shift for the whole query traverse (shift_rule "traverse": the shift whose result
    # has the lowest median score; issue 26: chosen in every fold with shifted validation
    # traverses built from the shared data, eligible only where it loses at most 0.01 AUC
    # against max_shift 0 on every unshifted dataset; the per-cell rule needed a cost of 5%
    # per column to keep the simulated 40 ms night, whose templates are mostly noise, and
    # then lost the shifted night pairs: docs/results/shift_rules.md); the acceptance rule is
    # the z statistic, z < -3.48, fitted on all of those datasets for precision 0.95 over
    # their queries pooled (the out-of-sample precision of the protocol's fits is in that
    # table). Online it runs with shifts per cell, as before shift_rule (online.ROBUST_ONLINE).
    "robust": Params(features="patch+hog", max_shift=8, shift_rule="traverse", q_window=20, ds=20, ds_min=10,
                     criterion="z", threshold=-3.48),
}


def warn_slow_candidates(params: Params, n_reference: int) -> None:
    """Warns (:class:`~seqslam_rs.errors.PerformanceWarning`) when ``params.candidates`` is
    set for a map of fewer than :data:`CANDIDATES_PAY_FROM` references, where the exhaustive
    search (``candidates=None``) is faster and exact."""
    if params.candidates is not None and n_reference < CANDIDATES_PAY_FROM:
        warnings.warn(
            f"candidates={params.candidates}: on {n_reference} references the exhaustive search "
            f"(candidates=None) is faster and exact; the candidate search pays from about "
            f"{CANDIDATES_PAY_FROM} references (docs/candidates.md)",
            PerformanceWarning,
            stacklevel=3,
        )


def resolve_threads(n_threads: int | None) -> int:
    """The thread count to use: ``n_threads``, else ``$SEQSLAM_RS_THREADS``, else all cores."""
    if n_threads is not None:
        return n_threads
    env = os.environ.get("SEQSLAM_RS_THREADS")
    if env is not None:
        # ASCII digits only: str.isdigit() also accepts "²", which int() refuses.
        if not re.fullmatch(r"[0-9]+", env.strip()) or not 1 <= int(env) <= MAX_THREADS:
            raise InvalidParameter(
                f"SEQSLAM_RS_THREADS: expected an integer from 1 to {MAX_THREADS}, got {env!r}"
            )
        return int(env)
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def resolve_simd(simd: str) -> str:
    """The instruction set to ask the core for: ``simd``, or ``$SEQSLAM_RS_SIMD`` for ``auto``."""
    if simd == "auto":
        env = os.environ.get("SEQSLAM_RS_SIMD", "auto")
        if env not in _CHOICES["simd"]:
            raise InvalidParameter(f"SEQSLAM_RS_SIMD: expected one of {list(_CHOICES['simd'])}, got {env!r}")
        return env
    return simd
