"""The result of a SeqSLAM run, with a lossless save/load."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .files import atomic_write, open_regular
from .memory import available_memory, format_size
from .params import Params

__all__ = ["MatchResult"]

_FORMAT = "seqslam_rs.MatchResult"
_VERSION = 1


@dataclass(eq=False)
class MatchResult:
    """Per-query matches of a query traverse against a reference traverse.

    Every array has one entry per query frame ``j`` (0-based, in traverse order).

    Attributes:
        reference_index: int64 ``[M]``, the reference frame (0-based) matched to query ``j``
            at that query frame (velocity-corrected; the ``openseqslam`` preset reports
            OpenSeqSLAM's trajectory start + ds/2 instead); ``-1`` where no full sequence
            exists (too close to the traverse ends, or every trajectory leaves the reference).
        velocity: float32 ``[M]``, speed ratio of the best trajectory, reference frames per
            query frame (NaN where ``reference_index == -1``).
        score: float32 ``[M]``, the best trajectory's score, lower = better: mean normalised
            difference (paper) or sum (openseqslam). NaN where no sequence.
        ratio: float32 ``[M]`` in ``[0, 1]``, uniqueness: best score over the best score of
            anchors farther than ``r_exclude//2`` from it, both measured from the lowest possible
            score (0 = unique or no other candidate, 1 = ambiguous, also when both are at that
            lowest score). NaN where no sequence. (Only a user matrix given to ``search``
            with cells below the floor of docs/algorithm.md can give a ratio above 1.)
        matched: bool ``[M]``, accepted by ``params.criterion``/``params.threshold``.
        params: the parameters used.
        difference: float32 ``[N, M]`` raw difference matrix (rows = reference, columns =
            query) when ``keep_matrices=True``, else ``None``.
        normalised: float32 ``[N, M]`` neighbourhood-normalised matrix, or ``None``.
        shift: int32 ``[M]``, with ``params.max_shift > 0``: the lateral shift in pixels
            whose overlap gave the matched cell (query column ``x`` against reference
            column ``x + shift``; 0 where no match; docs/algorithm.md, section 2c); ``None``
            without shifts and for ``match_matrix``/``match_descriptors`` runs (no templates;
            the online ``Localizer`` reports it per step, ``Match.shift``).
        n_reference: number of reference frames N.
    """

    reference_index: np.ndarray
    velocity: np.ndarray
    score: np.ndarray
    ratio: np.ndarray
    matched: np.ndarray
    params: Params
    n_reference: int
    difference: np.ndarray | None = None
    normalised: np.ndarray | None = None
    shift: np.ndarray | None = None
    extra: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.reference_index.shape[0])

    @property
    def z(self) -> np.ndarray:
        """float32 ``[M]``: the score as a z-statistic, ``sum / sqrt(L)`` over the ``L`` cells
        of the best sequence (``score * sqrt(ds)`` for the mean score, ``score / sqrt(ds)``
        for the sum). Its spread under unrelated places does not depend on ``ds``, so a
        threshold on it (``criterion="z"``) means the same at every sequence length
        (docs/algorithm.md, section 5). NaN where no sequence."""
        root = np.sqrt(np.float64(self.params.ds))
        scale = root if self.params.score == "mean" else 1 / root
        return (self.score.astype(np.float64) * scale).astype(np.float32)

    def __eq__(self, other: object) -> bool:
        """Equal arrays (NaN equal to NaN), parameters, sizes and extras."""
        if not isinstance(other, MatchResult):
            return NotImplemented
        for k in ("reference_index", "velocity", "score", "ratio", "matched", "difference", "normalised",
                  "shift"):
            a, b = getattr(self, k), getattr(other, k)
            if (a is None) != (b is None):
                return False
            if a is not None and not np.array_equal(a, b, equal_nan=a.dtype.kind == "f"):
                return False
        return (self.params, self.n_reference, self.extra) == (other.params, other.n_reference, other.extra)

    @property
    def n_query(self) -> int:
        """Number of query frames M."""
        return len(self)

    @property
    def approximate(self) -> bool:
        """Whether the run was the approximate candidate search (``params.candidates`` set):
        only anchors near a coarse shortlist were scored (docs/algorithm.md, section 10)."""
        return self.params.candidates is not None

    @classmethod
    def from_core(cls, d: dict, params: Params, n_reference: int) -> MatchResult:
        """Wraps the dict returned by the Rust core."""
        return cls(
            reference_index=d["reference_index"],
            velocity=d["velocity"],
            score=d["score"],
            ratio=d["ratio"],
            matched=d["matched"],
            params=params,
            n_reference=n_reference,
            difference=d.get("difference"),
            normalised=d.get("normalised"),
            shift=d.get("shift"),
        )

    def save(self, path: str | os.PathLike) -> Path:
        """Writes the result as a ``.npz`` file (atomically: a temporary file renamed).

        Every array, the parameters and ``extra`` (JSON-serialisable) are stored, so
        :meth:`load` gives back an equal result.
        """
        path = Path(path)
        meta = {
            "format": _FORMAT,
            "version": _VERSION,
            "params": self.params.to_dict(),
            "n_reference": self.n_reference,
            "extra": self.extra,
        }
        arrays = {
            k: getattr(self, k)
            for k in ("reference_index", "velocity", "score", "ratio", "matched")
        }
        for k in ("difference", "normalised", "shift"):
            if getattr(self, k) is not None:
                arrays[k] = np.asarray(getattr(self, k))
        return atomic_write(path, lambda f: np.savez(f, meta=np.array(json.dumps(meta)), **arrays))

    @classmethod
    def load(cls, path: str | os.PathLike) -> MatchResult:
        """Reads a file written by :meth:`save`. Anything else (a foreign, damaged or
        newer file, or one whose arrays do not have the dtypes and shapes of a result) is
        a ``ValueError`` naming the file."""
        path = Path(path)
        with open_regular(path, "seqslam_rs result file") as f:
            try:
                with np.load(f, allow_pickle=False) as z:
                    # Every member's shape and dtype from its .npy header before anything is
                    # decompressed: a small file must not expand into gigabytes first.
                    heads = {k: _member_header(z, k) for k in z.files}
                    if "meta" not in heads or int(np.prod(heads["meta"][0])) > 1 or \
                            heads["meta"][1].itemsize > _MAX_META:
                        raise ValueError("meta: expected one string of at most 1 MiB")
                    meta = json.loads(str(z["meta"]))
                    n_ref = meta.get("n_reference") if isinstance(meta, dict) else None
                    if type(n_ref) is not int or n_ref < 1:
                        raise ValueError("n_reference")
                    _check_arrays(path, {k: v for k, v in heads.items() if k != "meta"}, n_ref)
                    data = {k: z[k] for k in z.files if k != "meta"}
            except ValueError as e:
                if str(e).startswith(str(path)):
                    raise
                raise ValueError(f"{path}: not a seqslam_rs result file or a corrupted one ({e})") from None
            except Exception as e:  # noqa: BLE001 - zipfile, numpy and json each raise their own
                raise ValueError(
                    f"{path}: not a seqslam_rs result file ({type(e).__name__}: {e})") from None
        if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
            raise ValueError(f"{path}: not a seqslam_rs result file")
        version = meta.get("version")
        if type(version) is not int or version < 1:
            raise ValueError(f"{path}: not a seqslam_rs result file (version {version!r:.40})")
        if version > _VERSION:
            raise ValueError(
                f"{path}: result format version {version} is newer than this "
                f"seqslam_rs reads ({_VERSION})"
            )
        n_ref, extra = meta.get("n_reference"), meta.get("extra", {})
        if type(n_ref) is not int or n_ref < 1 or not isinstance(extra, dict):
            raise ValueError(f"{path}: corrupted result file (n_reference or extra)")
        if not isinstance(meta.get("params"), dict):
            raise ValueError(f"{path}: corrupted result file (params: expected an object)")
        try:
            params = Params.from_dict(meta["params"])
        except (ValueError, TypeError) as e:
            raise ValueError(f"{path}: corrupted result file (params: {e})") from None
        _check_arrays(path, data, n_ref)
        return cls(
            params=params,
            n_reference=n_ref,
            extra=extra,
            difference=data.pop("difference", None),
            normalised=data.pop("normalised", None),
            shift=data.pop("shift", None),
            **data,
        )


_PER_QUERY = {"reference_index": "<i8", "velocity": "<f4", "score": "<f4", "ratio": "<f4",
              "matched": "|b1"}


#: Largest ``meta`` member of a result file, bytes.
_MAX_META = 1 << 20


def _member_header(z: Any, name: str) -> tuple[tuple[int, ...], np.dtype]:
    """``(shape, dtype)`` of the member ``name`` of an open npz, from its .npy header only."""
    with z.zip.open(name + ".npy") as m:
        version = np.lib.format.read_magic(m)
        read = np.lib.format.read_array_header_1_0 if version == (1, 0) else \
            np.lib.format.read_array_header_2_0
        shape, _, dtype = read(m)
    return tuple(int(x) for x in shape), np.dtype(dtype)


def _check_arrays(path: Path, arrays: dict[str, Any], n_ref: int) -> None:
    """ValueError naming ``path`` unless ``arrays`` (arrays, or ``(shape, dtype)`` from the
    members' headers) are exactly the arrays of a result, and fit in the available memory."""
    heads = {k: (tuple(a.shape), a.dtype) if isinstance(a, np.ndarray) else a for k, a in arrays.items()}
    allowed = set(_PER_QUERY) | {"difference", "normalised", "shift"}
    if not set(_PER_QUERY) <= set(heads) <= allowed:
        raise ValueError(f"{path}: corrupted result file (arrays {sorted(heads)})")
    shape0 = heads["reference_index"][0]
    m = shape0[0] if len(shape0) == 1 else -1
    for k, dtype in _PER_QUERY.items():
        shape, dt = heads[k]
        if shape != (m,) or dt != np.dtype(dtype):
            raise ValueError(f"{path}: corrupted result file ({k}: {dt} {shape})")
    if "shift" in heads and heads["shift"] != ((m,), np.dtype("<i4")):
        raise ValueError(f"{path}: corrupted result file (shift: {heads['shift'][1]} {heads['shift'][0]})")
    for k in ("difference", "normalised"):
        if k in heads and heads[k] != ((n_ref, m), np.dtype(np.float32)):
            raise ValueError(f"{path}: corrupted result file ({k}: {heads[k][1]} {heads[k][0]})")
    need = sum(int(np.prod(shape, dtype=object)) * dt.itemsize for shape, dt in heads.values())
    if need > available_memory():
        raise ValueError(f"{path}: its arrays need {format_size(need)}, more than the available memory")
    idx = arrays["reference_index"]
    if isinstance(idx, np.ndarray) and idx.size and (idx.min() < -1 or idx.max() >= n_ref):
        raise ValueError(f"{path}: corrupted result file (reference_index outside -1 .. {n_ref - 1})")
