"""SeqSLAM from Python: every stage on numpy arrays, and the whole pipeline as ``match``.

Conventions (see ``docs/algorithm.md``): indices are 0-based; difference matrices are
float32 ``[N, M]`` with **rows = reference, columns = query**; templates are ``[n, H*W]``.

The Rust core releases the GIL while it computes and reads contiguous inputs in place:
do not modify an array from another thread while a call that was given it is running.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from . import _core
from .params import Params, resolve_simd, resolve_threads
from .result import MatchResult

__all__ = [
    "match",
    "match_matrix",
    "match_descriptors",
    "match_templates",
    "patch_normalise",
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


def _frames(x: Any, name: str) -> Any:
    """Arrays go to the core as they are; paths and lists are loaded as traverses."""
    if isinstance(x, (str, os.PathLike, list, tuple)):
        from .io import load_traverse

        return load_traverse(x).frames
    if hasattr(x, "frames") and isinstance(x.frames, np.ndarray):
        return x.frames
    return x


def match(
    reference: Any,
    query: Any,
    preset: str = "paper",
    *,
    params: Params | None = None,
    keep_matrices: bool = False,
    **overrides: Any,
) -> MatchResult:
    """Matches every query frame to the reference traverse with SeqSLAM.

    Args:
        reference: uint8 ``[N, H, W]`` grey frames already resized (for example 64x32), a
            ``seqslam_rs.io.Traverse``, or a folder / video path (loaded with the default
            preprocessing).
        query: the same for the query traverse, frames of the reference's size.
        preset: ``"paper"`` or ``"openseqslam"``, used when ``params`` is not given.
        params: a full :class:`Params` (``overrides`` still apply).
        keep_matrices: also return the raw and normalised ``[N, M]`` matrices.
        **overrides: any :class:`Params` field, e.g. ``ds=20``.

    Returns:
        A :class:`MatchResult` with one entry per query frame.

    Raises:
        TypeError: wrong dtype or dimensionality (the message names the argument).
        ValueError: bad parameters, empty traverses, frames of different sizes, or traverses
            too short for one full sequence.
    """
    p = _params(params, preset, overrides)
    simd, n_threads = _exec(p)
    ref, qry = _frames(reference, "reference"), _frames(query, "query")
    d = _core.match_frames(ref, qry, p.to_core(), bool(keep_matrices), simd, n_threads)
    return MatchResult.from_core(d, p, int(ref.shape[0]))


def match_templates(
    reference: np.ndarray,
    query: np.ndarray,
    preset: str = "paper",
    *,
    params: Params | None = None,
    keep_matrices: bool = False,
    **overrides: Any,
) -> MatchResult:
    """:func:`match` from templates already made by :func:`patch_normalise`
    (``reference [N, D]``, ``query [M, D]``, of ``params.template_dtype``)."""
    p = _params(params, preset, overrides)
    simd, n_threads = _exec(p)
    d = _core.match_templates(reference, query, p.to_core(), bool(keep_matrices), simd, n_threads)
    return MatchResult.from_core(d, p, int(np.shape(reference)[0]))


def match_matrix(
    matrix: np.ndarray,
    preset: str = "paper",
    *,
    params: Params | None = None,
    keep_matrices: bool = False,
    **overrides: Any,
) -> MatchResult:
    """Runs normalisation, sequence search and selection on your own difference matrix.

    Args:
        matrix: finite float32/float64 ``[N, M]``, rows = reference, columns = query,
            lower = more similar (e.g. cosine distances of learned descriptors). Any memory
            order.
        preset, params, keep_matrices, overrides: as in :func:`match` (the patch and SAD
            fields are unused here).
    """
    p = _params(params, preset, overrides)
    simd, n_threads = _exec(p)
    d = _core.match_matrix(matrix, p.to_core(), bool(keep_matrices), simd, n_threads)
    return MatchResult.from_core(d, p, int(np.shape(matrix)[0]))


def match_descriptors(
    reference: np.ndarray,
    query: np.ndarray,
    metric: str = "cosine",
    preset: str = "paper",
    *,
    params: Params | None = None,
    keep_matrices: bool = False,
    **overrides: Any,
) -> MatchResult:
    """SeqSLAM on float descriptors ``reference [N, K]`` and ``query [M, K]``.

    The distance matrix is computed in Rust (``metric`` = ``"cosine"``: 1 - cos,
    ``"euclidean"``: L2, ``"sad"``: mean absolute difference), then matched as in
    :func:`match_matrix`.
    """
    p = _params(params, preset, overrides)
    dist = distance_matrix(reference, query, metric, params=p)
    return match_matrix(dist, params=p, keep_matrices=keep_matrices)


def patch_normalise(frames: np.ndarray, params: Params | None = None, **overrides: Any) -> np.ndarray:
    """Patch-normalised templates ``[N, H*W]`` of frames ``[N, H, W]`` (uint8/float32/float64).

    Uses ``params.patch_size``, ``patch_mode`` and ``template_dtype``; returns uint8 or
    float32 templates (row-major flatten of each frame).
    """
    p = _params(params, "paper", overrides)
    _, n_threads = _exec(p)
    return _core.patch_normalise(frames, p.patch_size, p.patch_mode, p.template_dtype, n_threads)


def difference_matrix(
    reference: np.ndarray, query: np.ndarray, params: Params | None = None, **overrides: Any
) -> np.ndarray:
    """SAD difference matrix float32 ``[N, M]`` (rows = reference) of templates ``[N, D]``
    and ``[M, D]`` (both uint8 or both float32), scaled as ``params.sad_scale`` says."""
    p = _params(params, "paper", overrides)
    simd, n_threads = _exec(p)
    ref = np.asarray(reference)
    if ref.ndim != 2:
        raise TypeError(f"reference: expected a 2-D array of templates [N, D], got shape {ref.shape}")
    if ref.shape[0] == 0 or ref.shape[1] == 0:
        raise ValueError(f"reference: expected non-empty templates [N, D], got shape {ref.shape}")
    n, d = ref.shape
    if p.sad_scale == "reference":
        divisor = float(n)
    else:
        quantised = p.patch_mode == "paper" and ref.dtype == np.uint8
        divisor = float(d * (16 if quantised else 1))
    return _core.difference_matrix(ref, query, divisor, simd, n_threads)


def normalise_neighbourhood(matrix: np.ndarray, params: Params | None = None, **overrides: Any) -> np.ndarray:
    """Local neighbourhood normalisation of ``matrix [N, M]`` along the reference axis over
    ``params.r_window`` (``enhance`` mode, ``eps``); returns float32 ``[N, M]``."""
    p = _params(params, "paper", overrides)
    simd, n_threads = _exec(p)
    return _core.normalise_neighbourhood(matrix, p.r_window, p.enhance, p.eps, simd, n_threads)


def search(matrix: np.ndarray, params: Params | None = None, **overrides: Any) -> MatchResult:
    """Sequence search and match selection on a normalised matrix ``[N, M]`` (``+inf`` cells
    are never matched; NaN is an error)."""
    p = _params(params, "paper", overrides)
    simd, n_threads = _exec(p)
    d = _core.search(matrix, p.to_core(), simd, n_threads)
    return MatchResult.from_core(d, p, int(np.shape(matrix)[0]))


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
    return _core.trajectories(p.to_core())
