"""Frame rates and the average velocity ratio V_av between two traverses (paper IV.F)."""

from __future__ import annotations

import numpy as np

from .preprocess import _check_positive_finite


def _mean_spacing(name: str, value) -> float:
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 0:
        return _check_positive_finite(name, float(a))
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"{name} must be a number or a 1-D array of spacings, got shape {a.shape}")
    return _check_positive_finite(f"mean of {name}", float(a.mean()))


def frame_rate(timestamps) -> float | None:
    """Frames per second of a traverse from its frame timestamps (seconds, ``[N]``):
    ``1 / mean(diff(timestamps))``; None without timestamps, with fewer than 2, or when
    they are not finite and strictly increasing (e.g. folders of images)."""
    t = None if timestamps is None else np.asarray(timestamps, np.float64)
    if t is None or t.ndim != 1 or len(t) < 2 or not np.isfinite(t).all() or not (np.diff(t) > 0).all():
        return None
    return float(1.0 / np.mean(np.diff(t)))


def velocity_ratio(
    fps_reference: float | None = None,
    fps_query: float | None = None,
    spacing_reference=None,
    spacing_query=None,
) -> float:
    """Average relative velocity ``V_av`` (paper section IV.F).

    ``V_av`` is the expected number of REFERENCE frames advanced per QUERY frame, i.e.
    the slope of the true trajectory in the ``[reference, query]`` difference matrix
    (reference index ~ ``V_av`` * query index). SeqSLAM searches velocities around it.

    Give exactly one pair:

    * frame rates (both traverses at the same speed):
      ``V_av = fps_reference / fps_query``. Example: reference recorded at 15 fps, query
      at 30 fps -> each query frame spans 1/30 s, in which the reference advances
      15/30 = 0.5 frames: ``velocity_ratio(fps_reference=15, fps_query=30) == 0.5``.
    * mean frame spacings (distance travelled per frame, any length unit, the same for
      both; a number or a 1-D array of per-frame spacings whose mean is used):
      ``V_av = spacing_query / spacing_reference``. Example: reference frames every
      2 m, query frames every 1 m -> 0.5 reference frames per query frame.

    Returns:
        float:
            ``V_av`` > 0.
    """
    fps_given = fps_reference is not None or fps_query is not None
    sp_given = spacing_reference is not None or spacing_query is not None
    if fps_given and sp_given:
        raise ValueError(
            "velocity_ratio: give either (fps_reference, fps_query) or "
            "(spacing_reference, spacing_query), not both"
        )
    if fps_given:
        if fps_reference is None or fps_query is None:
            raise ValueError("velocity_ratio needs both fps_reference and fps_query")
        fr = _check_positive_finite("fps_reference", fps_reference)
        fq = _check_positive_finite("fps_query", fps_query)
        return fr / fq
    if sp_given:
        if spacing_reference is None or spacing_query is None:
            raise ValueError("velocity_ratio needs both spacing_reference and spacing_query")
        sr = _mean_spacing("spacing_reference", spacing_reference)
        sq = _mean_spacing("spacing_query", spacing_query)
        return sq / sr
    raise ValueError(
        "velocity_ratio needs (fps_reference, fps_query) or (spacing_reference, spacing_query)"
    )
