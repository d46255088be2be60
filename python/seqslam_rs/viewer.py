"""A self-contained HTML page to browse the matches of one run, query by query.

:func:`write_html` writes ``page.html`` and one sibling folder ``page_files/`` (the frame and
template sheets as PNG). The page needs no server, no internet and no script from
elsewhere: open it from disk. It shows the difference and normalised matrices (block
means when a side exceeds ``max_side`` cells, with the value under the pointer), the matches
on them coloured correct / wrong / not matched, and for the selected query its frame, the
matched and the true reference frames, their templates, score, ratio, velocity and the
chosen trajectory on a zoomed crop of the normalised matrix (exact cell values under the
pointer); with ground truth the PR curve with the current threshold marked. The matrices
and the zoom are oriented as the PNG figures of :mod:`seqslam_rs.plots`: queries left to
right, reference 0 at the bottom; matrices smaller than :data:`MATRIX_PX` are scaled up.

The selection is the URL fragment ``#q=J`` (0-based query index), so a view can be linked;
the element ``#selection`` carries ``data-query``, ``data-reference`` and ``data-correct``
(``true``, ``false``, or empty without truth for that query). Keys: left/right = previous /
next query (within the filter), n/p = next / previous wrong match.

A run with lateral shifts (``result.shift``, ``params.max_shift > 0``) says so in the counts line; with
``result.shift`` the selection line and the matrices' tooltip give the shift of the match
(``shift +8 px``: query column x compared with reference column x + 8), ``#selection`` has
``data-shift`` (empty without a match), and the compared columns are outlined on the query
and matched frames and templates.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import re
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import quote

import cv2
import numpy as np

from . import _core
from .evaluate import DEFAULT_POSITION, LoopEvaluation, correct_matches, precision_recall
from .files import atomic_write
from .groundtruth import GroundTruth
from .plots import QUERY_LABEL, REFERENCE_LABEL, colour_limits, pool_blocks
from .result import MatchResult

__all__ = ["write_html", "crop_half_width"]

#: Reference frames beyond the farthest trajectory cell on each side of the zoomed crop.
CROP_MARGIN = 3
#: CSS pixels of the longer side of a matrix on the page: smaller matrices are scaled up
#: (a 200-frame route is not 200 px with 1-px markers), block means are shown 1:1.
MATRIX_PX = 600
_SHEET_COLUMNS = 64
_MAX_PR_POINTS = 1000


def _frames_of(x: Any, name: str) -> np.ndarray | None:
    """uint8 ``[N, H, W]`` frames of an array or a Traverse (``.frames``), or None."""
    if x is None:
        return None
    frames = np.asarray(getattr(x, "frames", x))
    if frames.ndim != 3 or frames.dtype != np.uint8:
        raise ValueError(f"{name}: expected grey uint8 frames [N, H, W] or a Traverse, got "
                         f"{frames.dtype} {frames.shape}")
    return frames


def _sheet(images: np.ndarray) -> np.ndarray:
    """Images ``[N, h, w]`` tiled row-major into ``_SHEET_COLUMNS`` columns."""
    n, h, w = images.shape
    rows = math.ceil(n / _SHEET_COLUMNS)
    out = np.zeros((rows * h, _SHEET_COLUMNS * w), np.uint8)
    for i in range(n):
        r, c = divmod(i, _SHEET_COLUMNS)
        out[r * h:(r + 1) * h, c * w:(c + 1) * w] = images[i]
    return out


def _template_images(frames: np.ndarray, result: MatchResult) -> np.ndarray:
    """The patch-normalised templates of ``frames`` as viewable grey images (z = 0 is 128)."""
    p = result.params
    t = _core.patch_normalise(frames, p.patch_size, p.patch_mode, p.template_dtype, 1)
    t = np.asarray(t, np.float32).reshape(frames.shape)
    if p.template_dtype == "float32":
        t = 128 + 16 * t
    elif p.patch_mode == "openseqslam":  # 127 + round(z)
        t = 128 + 16 * (t - 127)
    return np.clip(np.round(t), 0, 255).astype(np.uint8)


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a, "<f4").tobytes()).decode("ascii")


def _png_uri(img: np.ndarray) -> str:
    ok, buf = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover - OpenCV always encodes a uint8 image
        raise RuntimeError("cannot encode PNG")
    return "data:image/png;base64," + base64.b64encode(buf.tobytes()).decode("ascii")


def _matrix(name: str, m: np.ndarray, max_side: int) -> dict[str, Any]:
    """One matrix for the page: a grey PNG (rows = reference) and the values shown on hover."""
    m = np.asarray(m, np.float32)
    shown = pool_blocks(m, max_side)
    # Limits of what is shown: block means of z-scores span far less than the cells do.
    lo, hi = colour_limits(shown)
    grey = np.where(np.isfinite(shown), shown, hi)
    grey = np.clip((grey - lo) / (hi - lo) * 255, 0, 255).astype(np.uint8)
    return {
        "name": name, "rows": int(m.shape[0]), "cols": int(m.shape[1]),
        "step_r": math.ceil(m.shape[0] / shown.shape[0]),
        "step_c": math.ceil(m.shape[1] / shown.shape[1]),
        "shape": list(shown.shape), "values": _b64(shown), "png": _png_uri(grey),
        "lo": lo, "hi": hi,
    }


def crop_half_width(traj: dict[str, Any]) -> int:
    """Reference frames on each side of a match in the zoomed crop: every cell of every
    trajectory of ``traj`` (``_core.trajectories``), plus :data:`CROP_MARGIN`."""
    reach = max(abs(o - traj["report_offset"]) for offs in traj["reference_offsets"] for o in offs)
    return int(reach) + CROP_MARGIN


def _crops(m: np.ndarray, ref: np.ndarray, q_offsets: list[int], h: int) -> str:
    """``[M, 2h + 1, L]`` float32 crops of ``m`` around each match, rows = reference
    ``ref - h ..= ref + h``, columns = the sequence's queries (NaN outside the matrix, and
    for queries without a match), base64."""
    n, n_query = m.shape
    rr = ref[:, None] + np.arange(-h, h + 1)[None, :]
    qq = np.arange(n_query)[:, None] + np.asarray(q_offsets)[None, :]
    ok = (ref[:, None, None] >= 0) & (rr[:, :, None] >= 0) & (rr[:, :, None] < n) \
        & (qq[:, None, :] >= 0) & (qq[:, None, :] < n_query)
    vals = m[np.clip(rr, 0, n - 1)[:, :, None], np.clip(qq, 0, n_query - 1)[:, None, :]]
    return _b64(np.where(ok, vals, np.nan).astype(np.float32))


def _nullable(a: np.ndarray) -> list[float | None]:
    return [None if not np.isfinite(v) else round(float(v), 6) for v in a]


def _truth(result: MatchResult, gt: GroundTruth | None, tolerance: float, position: str,
           loops: LoopEvaluation | None = None
           ) -> tuple[list[int], list[bool | None], dict[str, Any] | None]:
    """Per query: the true reference nearest to the match (-1 without truth), whether the
    reported reference is correct (None without truth; also for matches the criterion did
    not accept), and the PR curve. With ``loops`` (loop closures of one traverse), an
    accepted closure of a frame that revisits nothing is wrong, and the curve is that
    evaluation's."""
    m = len(result)
    if gt is None:
        return [-1] * m, [None] * m, None
    if gt.n_query != m:
        raise ValueError(f"ground_truth: expected {m} queries like the result, got {gt.n_query}")
    ok = correct_matches(result, gt, tolerance, position=position)
    near, correct = [], []
    for j, refs in enumerate(gt.references):
        if refs.size == 0:
            near.append(-1)
            correct.append(False if loops is not None and result.matched[j] else None)
            continue
        r = int(result.reference_index[j])
        near.append(int(refs[np.argmin(np.abs(refs - r))]) if r >= 0 else int(refs[0]))
        correct.append(bool(ok[j]))
    curve = loops.curve if loops is not None else precision_recall(
        result, gt, tolerance=tolerance, position=position)
    if curve is None:  # loop closures of a traverse that revisits nothing
        return near, correct, None
    keep = np.unique(np.linspace(0, len(curve.recall) - 1,
                                 min(len(curve.recall), _MAX_PR_POINTS)).astype(int))
    thr = result.params.threshold
    below = curve.values < thr if result.params.criterion == "score" else curve.values <= thr
    at = int(np.flatnonzero(below)[-1]) if below.any() else 0
    pr = {"recall": [float(x) for x in curve.recall[keep]],
          "precision": [float(x) for x in curve.precision[keep]],
          "at": [float(curve.recall[at]), float(curve.precision[at])],
          "statistic": curve.statistic}
    return near, correct, pr


def _json_for_script(data: Any) -> str:
    # Inside <script>, "</" would end the element: escape "<" (and keep the JSON ASCII).
    return json.dumps(data, ensure_ascii=True, allow_nan=False).replace("<", "\\u003c")


def write_html(
    path: str | os.PathLike,
    result: MatchResult,
    reference: Any = None,
    query: Any = None,
    ground_truth: GroundTruth | None = None,
    tolerance: float = 0,
    title: str = "",
    reference_names: list[Any] | None = None,
    query_names: list[Any] | None = None,
    max_side: int = 600,
    position: str = DEFAULT_POSITION,
    reference_templates: np.ndarray | None = None,
    loop_closures: LoopEvaluation | None = None,
) -> Path:
    """Writes the page ``path`` (and its folder ``<stem>_files/``) for ``result``.

    Args:
        path: the HTML file to write (its parent must exist).
        result: the run; with ``keep_matrices=True`` the page shows the matrices too, with
            ``result.shift`` the lateral shift of each match.
        reference, query: the grey uint8 frames ``[N, H, W]`` / ``[M, H, W]`` that were
            matched (arrays or :class:`~seqslam_rs.io.Traverse`), or None to leave them out.
        ground_truth: per-query truth (0-based), or None.
        tolerance: frames within which a match counts as correct.
        title: shown at the top (escaped).
        reference_names, query_names: file names or frame numbers shown with the frames'
            indices (default: the Traverses' names, if any).
        max_side: matrices with a side above this many cells are shown as block means.
        position: where a match's error is measured for correct / wrong: ``"reported"``
            (the reported pair, the default of every evaluation) or ``"centre"`` (the
            sequence's centre); see :func:`seqslam_rs.evaluate.localisation_error`.
        reference_templates: uint8 ``[N, H, W]`` template images to show when the reference
            frames are not available (e.g. a map's templates), or None.
        loop_closures: for loop closures of one traverse (``reference`` = ``query``), their
            :func:`~seqslam_rs.evaluate.evaluate_loops`: an accepted closure of a frame that
            revisits nothing is then shown wrong, and the PR panel is that evaluation's curve.

    Returns the path of the page.
    """
    path = Path(path)
    ref_frames, qry_frames = _frames_of(reference, "reference"), _frames_of(query, "query")
    m = len(result)
    if qry_frames is not None and len(qry_frames) != m:
        raise ValueError(f"query: expected {m} frames like the result, got {len(qry_frames)}")
    if ref_frames is not None and len(ref_frames) != result.n_reference:
        raise ValueError(f"reference: expected {result.n_reference} frames like the result, "
                         f"got {len(ref_frames)}")
    traj = _core.trajectories(result.params.compiled)
    near, correct, pr = _truth(result, ground_truth, tolerance, position, loop_closures)
    files = path.parent / f"{path.stem}_files"
    sheets: dict[str, Any] = {}
    for name, frames in (("reference", ref_frames), ("query", qry_frames)):
        kinds = []
        if frames is not None:
            kinds = [("frames", frames)]
            if result.params.features == "patch":  # HOG templates are not images
                kinds.append(("templates", _template_images(frames, result)))
        elif name == "reference" and reference_templates is not None:
            kinds = [("templates", np.asarray(reference_templates, np.uint8))]
        for kind, images in kinds:
            files.mkdir(exist_ok=True)
            fname = f"{name}_{kind}.png"
            if not cv2.imwrite(str(files / fname), _sheet(images)):
                # A page whose images are missing must not pass for a finished one.
                raise OSError(f"cannot write the image sheet {files / fname}")
            # A relative URL: quoted, so that any file name (quotes, '#', spaces) works.
            sheets[f"{name}_{kind}"] = f"{quote(files.name)}/{fname}"
            sheets[f"{name}_size"] = [int(images.shape[2]), int(images.shape[1])]
    matrices = [_matrix(n, a, max_side) for n, a in (("difference", result.difference),
                                                      ("normalised", result.normalised))
                if a is not None]
    crop_src = result.normalised if result.normalised is not None else result.difference
    half = crop_half_width(traj)
    names = {
        "reference": [str(x) for x in (reference_names or getattr(reference, "names", None) or [])],
        "query": [str(x) for x in (query_names or getattr(query, "names", None) or [])],
    }
    data = {
        "title": title,
        "n_reference": result.n_reference,
        "n_query": m,
        "params": result.params.to_dict(),
        "tolerance": tolerance,
        "reference_index": [int(x) for x in result.reference_index],
        "score": _nullable(result.score),
        "ratio": _nullable(result.ratio),
        "velocity": _nullable(result.velocity),
        "matched": [bool(x) for x in result.matched],
        "shift": None if result.shift is None else [int(x) for x in result.shift],
        "truth": near,
        "correct": correct,
        "pr": pr,
        "trajectories": traj,
        "matrices": matrices,
        "crop": None if crop_src is None else {
            "half": half,
            "name": "normalised" if result.normalised is not None else "difference",
            "values": _crops(np.asarray(crop_src, np.float32), result.reference_index,
                             traj["query_offsets"], half),
            **dict(zip(("lo", "hi"), colour_limits(np.asarray(crop_src, np.float32))))},
        "sheets": sheets,
        "sheet_columns": _SHEET_COLUMNS,
        "names": names,
        "matrix_px": MATRIX_PX,
        "labels": {"query": QUERY_LABEL, "reference": REFERENCE_LABEL},
    }
    fill = {"__TITLE__": html.escape(title or "seqslam_rs matches"),
            "__DATA__": _json_for_script(data)}
    # One pass: a title that contains a marker is not substituted again.
    page = re.sub(r"__TITLE__|__DATA__", lambda m: fill[m.group(0)], _page())
    return atomic_write(path, lambda f: f.write(page.encode("utf-8")))


def _page() -> str:
    """The page's HTML, CSS and script (``viewer_page.html`` beside this module), with the
    ``__TITLE__`` and ``__DATA__`` slots that :func:`write_html` fills."""
    return (resources.files(__package__) / "viewer_page.html").read_text(encoding="utf-8")
