"""SeqSLAM from Python: every stage on numpy arrays, and the whole pipeline as ``match``.

Conventions (see ``docs/algorithm.md``): indices are 0-based; difference matrices are
float32 ``[N, M]`` with **rows = reference, columns = query**; templates are ``[n, H*W]``.

The Rust core releases the GIL while it computes and reads contiguous inputs in place:
do not modify an array from another thread while a call that was given it is running.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from . import _core
from .errors import InvalidParameter, OutOfMemory
from .memory import available_memory, format_size, resolve_budget
from .params import Params, resolve_simd, resolve_threads, warn_slow_candidates
from .result import MatchResult

__all__ = [
    "match",
    "match_matrix",
    "match_descriptors",
    "match_templates",
    "patch_normalise",
    "make_templates",
    "difference_matrix",
    "normalise_neighbourhood",
    "search",
    "trajectories",
]


def _params(params: Params | None, preset: str, overrides: dict[str, Any]) -> Params:
    if params is not None:
        if not isinstance(params, Params):
            raise TypeError(f"params: expected a seqslam_rs.Params, got {type(params).__name__}")
        return params.replace(**overrides) if overrides else params
    return Params.preset(preset, **overrides)


def _exec(p: Params) -> tuple[str, int]:
    return resolve_simd(p.simd), resolve_threads(p.n_threads)


def _rows(x: Any, name: str) -> int:
    """Length of the first axis of the array argument ``name`` (TypeError otherwise)."""
    shape = np.shape(x)
    if len(shape) == 0:
        raise TypeError(f"{name}: expected an array, got {type(x).__name__}")
    return int(shape[0])


@contextlib.contextmanager
def progress_bar(
    enabled: bool, desc: str = "matching", unit: str = "query"
) -> Iterator[Callable[[int, int], None] | None]:
    """A ``(done, total)`` callback drawing a tqdm bar (over queries by default), or ``None``
    when off."""
    if not enabled:
        yield None
        return
    from tqdm.auto import tqdm

    bar = tqdm(total=0, unit=unit, desc=desc)

    def tick(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    try:
        yield tick
    finally:
        bar.close()


def _run(core_fn: Callable[..., Any], *args: Any, keep: bool, shape: tuple[int, int], progress: bool) -> Any:
    """Checks that kept ``[N, M]`` matrices fit, then runs a blocked core call with a
    progress bar (its callback is the last argument)."""
    n, m = shape
    if keep:
        need = 2 * 4 * n * m
        if need > available_memory():
            raise OutOfMemory(
                f"keep_matrices: the raw and normalised [{n}, {m}] float32 matrices need "
                f"{format_size(need)}, more than the {format_size(available_memory())} available; "
                "keep_matrices=False (the default) needs only max_memory"
            )
    with progress_bar(progress) as tick:
        return core_fn(*args, tick)


def _check_topic(topic: str | None, *sources: Any) -> None:
    """An :class:`InvalidParameter` when an image ``topic`` is given but none of
    ``sources`` is a ROS bag (it would be ignored)."""
    if topic is None:
        return
    from .io.rosbag import is_bag

    if not any(is_bag(x) for x in sources):
        raise InvalidParameter(f"topic: {topic!r} is an image topic of a ROS bag, but neither the "
                               "reference nor the query is a ROS bag")


def _frames(x: Any, name: str, p: Params, progress: bool = False, topic: str | None = None) -> Any:
    """Arrays go to the core as they are; paths and lists are loaded as traverses, resized
    to the front end's :attr:`Params.load_size` (with a loading bar when ``progress``); a
    ROS bag's image ``topic`` is read."""
    if isinstance(x, (str, os.PathLike, list, tuple)):
        # Here, not at the top: io and camera load OpenCV, which `import seqslam_rs` does not need.
        from .camera import Preprocess
        from .io import is_bag, load_traverse

        kw = {"topic": topic} if is_bag(x) else {}
        return load_traverse(x, Preprocess(size=p.load_size), progress=progress, **kw).frames
    if hasattr(x, "frames") and isinstance(x.frames, np.ndarray):
        return x.frames
    return x


def _at_frames(p: Params, frames: Any) -> Params:
    """``p`` for the frame size of ``frames [N, H, W]`` (:meth:`Params.at_frame_size`; other
    shapes are left for the core to name)."""
    shape = getattr(frames, "shape", ())
    return p.at_frame_size(int(shape[1]), int(shape[2])) if len(shape) == 3 and 0 not in shape[1:] else p


def match(
    reference: Any,
    query: Any,
    preset: str = "paper",
    *,
    params: Params | None = None,
    keep_matrices: bool = False,
    max_memory: int | str | None = None,
    progress: bool = False,
    topic: str | None = None,
    **overrides: Any,
) -> MatchResult:
    """Matches every query frame to the reference traverse with SeqSLAM.

    Args:
        reference: uint8 ``[N, H, W]`` grey frames already resized (for example 64x32), a
            ``seqslam_rs.io.Traverse``, or a folder / video / ROS bag path (loaded with the
            default preprocessing at the front end's size, :attr:`Params.load_size`: 64x32,
            or ``hog_size`` with ``features="hog"``).
        query: the same for the query traverse, frames of the reference's size.
        preset: used when ``params`` is not given: ``"paper"`` (the paper's settings),
            ``"openseqslam"`` (OpenSeqSLAM's) or ``"robust"`` (patch and HOG templates,
            ``features="patch+hog"``, normalised across queries, accepted below a z-score
            threshold fitted out of sample; docs/algorithm.md, section 1c).
        params: a full :class:`Params` (``overrides`` still apply).
        keep_matrices: also return the raw and normalised ``[N, M]`` matrices (8 N M bytes;
            a ``MemoryError`` says so up front when they cannot fit).
        max_memory: bytes (or a string such as ``"512MiB"``) for the working set of the
            blocked pipeline besides the templates; the query block size follows from it.
            Default: a quarter of the available memory, at most 1 GiB. Results do not depend
            on it (docs/algorithm.md, section 6).
        progress: draw tqdm progress bars over the queries, and over the files when a
            path is loaded (default False, as everywhere in the Python API: ``io.load_*``,
            ``distributed.match``; the CLI draws them unless ``--quiet``).
        topic: the image topic read from every ROS bag path among ``reference`` and
            ``query`` (``seqslam_rs.io.load_traverse(path, topic=...)``); required for a
            bag, an error when neither is one. Bags with different topics: load each with
            ``load_traverse`` and pass the traverses.
        **overrides: any :class:`Params` field, e.g. ``ds=20``.

    Returns:
        A :class:`MatchResult` with one entry per query frame.

    Raises:
        TypeError: wrong dtype or dimensionality (the message names the argument).
        ValueError: bad parameters, empty traverses, frames of different sizes, traverses
            too short for one full sequence, or a ``max_memory`` below one query block (the
            message gives the minimum); a bag path without ``topic`` (the message lists its
            image topics).
        KeyboardInterrupt: Ctrl-C, honoured between blocks.
    """
    p = _params(params, preset, overrides)
    simd, n_threads = _exec(p)
    budget = resolve_budget(max_memory)
    _check_topic(topic, reference, query)
    ref, qry = (_frames(x, name, p, progress, topic)
                for x, name in ((reference, "reference"), (query, "query")))
    n, m = _rows(ref, "reference"), _rows(qry, "query")
    warn_slow_candidates(p, n)
    p = _at_frames(p, ref)

    def run(q: Params) -> MatchResult:
        args = (ref, qry, q.compiled, bool(keep_matrices), budget, simd, n_threads)
        d = _run(_core.match_frames, *args, keep=keep_matrices, shape=(n, m), progress=progress)
        return MatchResult.from_core(d, q, n)

    return by_traverse_shift(run, p) if p.shift_rule == "traverse" and p.max_shift > 0 else run(p)


def by_traverse_shift(run: Callable[[Params], MatchResult], p: Params) -> MatchResult:
    """``shift_rule="traverse"``: ``run`` (a whole match of the query traverse) once per
    shift of ``p``, in the order the core tries them (0, -1, 1, ... steps), each comparing
    only that shift (``shift_step``, no penalty); the result whose median score over the
    queries with a finite one is lowest, the first on ties (docs/algorithm.md, section 2c)."""
    best: tuple[float, MatchResult] | None = None
    for k, *_ in max(_core.shift_overlaps(p.compiled), key=len):
        r = run(p.replace(shift_rule="cell", shift_penalty=0.0, shift_step=k))
        scores = r.score[np.isfinite(r.score)]
        median = float(np.median(scores)) if len(scores) else np.inf
        if best is None or median < best[0]:
            best = (median, r)
    assert best is not None  # max_shift > 0: at least the unshifted overlap
    return dataclasses.replace(best[1], params=p)


def lower_of(a: MatchResult, b: MatchResult, params: Params) -> MatchResult:
    """Per query, of two results of the same queries under the same search (the two parts
    of ``features="patch+hog"``, :meth:`Params.parts`): ``b``'s where its score is lower,
    else ``a``'s (the core's rule, ``_core.lower``; the kept part's ``shift`` when both
    have one); no matrices are kept."""
    cols = ("reference_index", "velocity", "score", "ratio", "matched", "shift")
    d = _core.lower(*({k: getattr(r, k) for k in cols if getattr(r, k) is not None} for r in (a, b)))
    return MatchResult.from_core(d, params, a.n_reference)


def match_templates(
    reference: np.ndarray,
    query: np.ndarray,
    preset: str = "paper",
    *,
    params: Params | None = None,
    keep_matrices: bool = False,
    max_memory: int | str | None = None,
    progress: bool = False,
    **overrides: Any,
) -> MatchResult:
    """:func:`match` from templates already made by :func:`make_templates` (or
    :func:`patch_normalise`): ``reference [N, D]``, ``query [M, D]``, of
    ``params.template_dtype`` and made by ``params.features``; ``max_memory`` and
    ``progress`` as in :func:`match`. With ``max_shift > 0`` they must be
    :func:`make_templates`' column-major templates of frames of ``params.hog_size`` (a
    templates array does not record its layout or frame size: only its length is checked)."""
    p = _params(params, preset, overrides)
    simd, n_threads = _exec(p)
    budget = resolve_budget(max_memory)
    n, m = _rows(reference, "reference"), _rows(query, "query")
    warn_slow_candidates(p, n)

    def run(q: Params) -> MatchResult:
        args = (reference, query, q.compiled, bool(keep_matrices), budget, simd, n_threads)
        d = _run(_core.match_templates, *args, keep=keep_matrices, shape=(n, m), progress=progress)
        return MatchResult.from_core(d, q, n)

    return by_traverse_shift(run, p) if p.shift_rule == "traverse" and p.max_shift > 0 else run(p)


def match_matrix(
    matrix: np.ndarray,
    preset: str = "paper",
    *,
    params: Params | None = None,
    keep_matrices: bool = False,
    max_memory: int | str | None = None,
    progress: bool = False,
    **overrides: Any,
) -> MatchResult:
    """Runs normalisation, sequence search and selection on your own difference matrix.

    Args:
        matrix: finite float32/float64 ``[N, M]``, rows = reference, columns = query,
            lower = more similar (e.g. cosine distances of learned descriptors). Any memory
            order (a ``numpy.memmap`` too: it is read block by block, never copied whole;
            the file must stay unchanged during the call, since truncating a mapped file
            kills the process with SIGBUS).
        preset, params, keep_matrices, max_memory, progress, overrides: as in :func:`match`
            (the patch and SAD fields are unused here).
    """
    p = _params(params, preset, overrides)
    simd, n_threads = _exec(p)
    budget = resolve_budget(max_memory)
    n, m = (int(x) for x in np.shape(matrix)[:2]) if np.ndim(matrix) == 2 else (0, 0)
    d = _run(
        _core.match_matrix, matrix, p.compiled, bool(keep_matrices), budget, simd, n_threads,
        keep=keep_matrices, shape=(n, m), progress=progress,
    )  # fmt: skip
    return MatchResult.from_core(d, p, n)


# The distances match_descriptors computes.
_METRICS = ("cosine", "euclidean", "sad")


def match_descriptors(
    reference: np.ndarray,
    query: np.ndarray,
    preset: str = "paper",
    *,
    metric: str = "cosine",
    params: Params | None = None,
    keep_matrices: bool = False,
    max_memory: int | str | None = None,
    progress: bool = False,
    **overrides: Any,
) -> MatchResult:
    """SeqSLAM on float descriptors ``reference [N, K]`` and ``query [M, K]``.

    The distances are computed in Rust block by block (``metric``, keyword-only:
    ``"cosine"``: 1 - cos, ``"euclidean"``: L2, ``"sad"``: mean absolute difference), then
    matched as in :func:`match_matrix`. ``preset`` (positional third, as in :func:`match`),
    ``params``, ``keep_matrices``, ``max_memory``, ``progress`` and ``overrides`` as in
    :func:`match`.

    Raises:
        ValueError: ``preset`` is a metric name (``metric`` is keyword-only), an unknown
            ``metric``, or as in :func:`match`.
    """
    if preset in _METRICS:
        # The metric used to be the third positional argument: say so rather than
        # "unknown preset".
        raise ValueError(f"preset: {preset!r} is a metric, not a preset; pass "
                         f"metric={preset!r} (metric is keyword-only)")
    p = _params(params, preset, overrides)
    simd, n_threads = _exec(p)
    budget = resolve_budget(max_memory)
    n, m = _rows(reference, "reference"), _rows(query, "query")
    args = (reference, query, metric, p.compiled, bool(keep_matrices), budget, simd, n_threads)
    d = _run(_core.match_descriptors, *args, keep=keep_matrices, shape=(n, m), progress=progress)
    return MatchResult.from_core(d, p, n)


def patch_normalise(frames: np.ndarray, params: Params | None = None, **overrides: Any) -> np.ndarray:
    """Patch-normalised templates ``[N, H*W]`` of frames ``[N, H, W]`` (uint8/float32/float64).

    Uses ``params.patch_size``, ``patch_mode`` and ``template_dtype``; returns uint8 or
    float32 templates (row-major flatten of each frame). Parameters with ``max_shift > 0``
    are refused: shifts need column-major templates, which :func:`make_templates` makes.
    """
    p = _params(params, "paper", overrides)
    if p.max_shift > 0:
        raise InvalidParameter("max_shift: expected 0 for patch_normalise (row-major templates); "
                               "make_templates makes the column-major templates shifts need")
    _, n_threads = _exec(p)
    return _core.patch_normalise(frames, p.patch_size, p.patch_mode, p.template_dtype, n_threads)


def make_templates(frames: np.ndarray, params: Params | None = None, **overrides: Any) -> np.ndarray:
    """Templates ``[N, D]`` of frames ``[N, H, W]`` by the front end of ``params``.

    ``features="patch"``: :func:`patch_normalise` (uint8, float32 or float64 frames,
    ``D = H*W``). ``features="hog"``: HOG of uint8 frames with ``hog_cell``, ``hog_bins``
    and ``hog_block`` (``D = (H//cell - block + 1) (W//cell - block + 1) block^2 bins``;
    uint8 templates hold ``round(255 v)``, float32 ones ``v`` in ``[0, 1)``;
    docs/algorithm.md, section 1b). ``features="patch+hog"``: both, the patch values first,
    for frames of any size (``hog_size`` is theirs: :meth:`Params.at_frame_size`; match such
    templates with that ``hog_size``). With ``max_shift > 0`` each front end's template is
    laid out column-major over its grid, for frames of ``hog_size`` (arrays set it to
    theirs; docs/algorithm.md, section 2c). Stored as ``params.template_dtype``; honours
    ``params.simd`` and ``params.n_threads`` (the same bits at every instruction set).
    """
    p = _at_frames(_params(params, "paper", overrides), frames)
    simd, n_threads = _exec(p)
    return _core.templates(frames, p.compiled, simd, n_threads)


def difference_matrix(
    reference: np.ndarray, query: np.ndarray, params: Params | None = None, **overrides: Any
) -> np.ndarray:
    """SAD difference matrix float32 ``[N, M]`` (rows = reference) of templates ``[N, D]``
    and ``[M, D]`` (both uint8 or both float32), scaled as ``params.sad_scale`` says for
    templates of their dtype; with ``params.max_shift > 0`` the lowest over the lateral
    shifts (docs/algorithm.md, section 2c)."""
    p = _params(params, "paper", overrides)
    if p.features == "patch+hog":
        raise ValueError("features: expected 'patch' or 'hog' (features='patch+hog' has one matrix "
                         "per part: Params.parts() gives each part's params and template columns)")
    simd, n_threads = _exec(p)
    ref = np.asarray(reference)
    if ref.ndim != 2:
        raise TypeError(f"reference: expected a 2-D array of templates [N, D], got shape {ref.shape}")
    if ref.shape[0] == 0 or ref.shape[1] == 0:
        raise ValueError(f"reference: expected non-empty templates [N, D], got shape {ref.shape}")
    return _core.difference_matrix(ref, query, p.compiled, simd, n_threads)


def normalise_neighbourhood(matrix: np.ndarray, params: Params | None = None, **overrides: Any) -> np.ndarray:
    """Local neighbourhood normalisation of ``matrix [N, M]`` along the reference axis over
    ``params.r_window`` (``enhance`` mode, ``eps``); returns float32 ``[N, M]``."""
    p = _params(params, "paper", overrides)
    simd, n_threads = _exec(p)
    return _core.normalise_neighbourhood(matrix, p.r_window, p.enhance, p.eps, simd, n_threads)


def normalise_queries(matrix: np.ndarray, params: Params | None = None, **overrides: Any) -> np.ndarray:
    """Normalisation across queries of ``matrix [N, M]`` (rows = reference, columns = query;
    normally the output of :func:`normalise_neighbourhood`): cell ``[i, j]`` becomes the
    z-score of row ``i`` over the columns ``j - q_window//2 ..= j + q_window//2`` (clipped),
    population std plus ``params.eps``; returns float32 ``[N, M]``. ``params.q_window`` must
    be >= 1 (docs/algorithm.md, section 3b)."""
    p = _params(params, "paper", overrides)
    if p.q_window < 1:
        raise ValueError(f"q_window: expected an integer >= 1, got {p.q_window}")
    simd, n_threads = _exec(p)
    return _core.normalise_queries(matrix, p.q_window, p.eps, simd, n_threads)


def search(matrix: np.ndarray, params: Params | None = None, **overrides: Any) -> MatchResult:
    """Sequence search and match selection on a normalised matrix ``[N, M]`` (``+inf`` cells
    are never matched; NaN is an error)."""
    p = _params(params, "paper", overrides)
    simd, n_threads = _exec(p)
    d = _core.search(matrix, p.compiled, simd, n_threads)
    return MatchResult.from_core(d, p, _rows(matrix, "matrix"))


def distance_matrix(
    reference: np.ndarray, query: np.ndarray, metric: str = "cosine", params: Params | None = None
) -> np.ndarray:
    """Distances float32 ``[N, M]`` (rows = reference) between float descriptors
    ``reference [N, K]`` and ``query [M, K]``; ``metric`` is cosine, euclidean or sad."""
    p = params or Params()
    simd, n_threads = _exec(p)
    return _core.distance_matrix(reference, query, metric, simd, n_threads)


def trajectories(params: Params | None = None, **overrides: Any) -> dict[str, Any]:
    """The realised trajectory set (velocities, query and reference offsets) of ``params``."""
    p = _params(params, "paper", overrides)
    return _core.trajectories(p.compiled)
