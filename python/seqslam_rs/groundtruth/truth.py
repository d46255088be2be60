"""The ground-truth type (:class:`GroundTruth`) and the constructors that need no file:
index-aligned traverses, per-query lists, dense matrices."""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Iterable, Mapping, Sequence
from typing import Union

import numpy as np

PathLike = Union[str, "os.PathLike[str]"]


def _check_count(name: str, v) -> int:
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
    return int(v)


def _check_mpf(v) -> float | None:
    if v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"metres_per_frame must be a positive number or None, got {v!r}") from None
    if not math.isfinite(f) or f <= 0:
        raise ValueError(f"metres_per_frame must be a positive number or None, got {v!r}")
    return f


def _positions(name: str, xy, n: int) -> np.ndarray | None:
    """Validated read-only float64 copy of ``[n, 2]`` finite positions (or None)."""
    if xy is None:
        return None
    a = np.array(xy, dtype=np.float64)
    if a.shape != (n, 2):
        raise ValueError(f"{name}: expected float [{n}, 2] positions in metres, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        i = int(np.flatnonzero(~np.isfinite(a).all(axis=1))[0])
        raise ValueError(f"{name}: frame {i} has a non-finite position {a[i].tolist()}")
    a.setflags(write=False)
    return a


def _round_half_up(x: np.ndarray) -> np.ndarray:
    return np.floor(np.asarray(x, dtype=np.float64) + 0.5).astype(np.int64)


def _int_field(value: str, where: str, column: str) -> int:
    try:
        f = float(value)
    except ValueError:
        raise ValueError(f"{where}: {column} value {value!r} is not a number") from None
    if not math.isfinite(f) or f != math.floor(f):
        raise ValueError(f"{where}: {column} value {value!r} is not an integer index")
    return int(f)


def _range_error(where: str, what: str, raw: int, n: int, one_based: bool) -> ValueError:
    lo, hi = (1, n) if one_based else (0, n - 1)
    msg = (
        f"{where}: {what} index {raw} is out of range for a {what} traverse of {n} frames "
        f"(valid {lo}..{hi}, {'1' if one_based else '0'}-based)"
    )
    if not one_based and raw == n:
        msg += "; the file may use 1-based indices (pass one_based=True)"
    if one_based and raw == 0:
        msg += "; the file may use 0-based indices (pass one_based=False)"
    return ValueError(msg)


class GroundTruth:
    """Correct reference indices for every query index.

    Args:
        references (sequence of length ``n_query``):
            ``references[q]`` = the correct reference indices (0-based ints) of query ``q``;
            empty (or ``None``) when the query has no truth. Duplicates are removed and the
            indices sorted.
        n_reference (int):
            Number of frames of the reference traverse.
        n_query (int, optional):
            Number of frames of the query traverse; default ``len(references)`` (must match).
        metres_per_frame (float, optional):
            Mean distance between consecutive REFERENCE frames, in metres, if known; used by
            :meth:`distance_metres` to convert frame errors into metres when there are no
            positions.
        source (str):
            Where the truth came from (for messages).
        reference_positions, query_positions (float ``[n_reference, 2]`` and ``[n_query, 2]``, optional):
            Positions of every frame in metres, in one planar frame (both or neither); when
            given, errors in metres are distances between them (:meth:`distance_metres`).

    The object is immutable; all indices are 0-based.
    """

    __slots__ = ("_refs", "_n_reference", "_n_query", "_mpf", "_source", "_ref_xy", "_qry_xy")

    def __init__(
        self,
        references: Sequence[Iterable[int] | None],
        n_reference: int,
        n_query: int | None = None,
        metres_per_frame: float | None = None,
        source: str = "",
        *,
        reference_positions: np.ndarray | None = None,
        query_positions: np.ndarray | None = None,
    ) -> None:
        n_reference = _check_count("n_reference", n_reference)
        refs_in = list(references)
        if n_query is None:
            n_query = len(refs_in)
        n_query = _check_count("n_query", n_query)
        if len(refs_in) != n_query:
            raise ValueError(
                f"GroundTruth needs one entry per query: got {len(refs_in)} entries "
                f"for n_query={n_query}"
            )
        refs: list[np.ndarray] = []
        for q, r in enumerate(refs_in):
            if r is None:
                a = np.zeros(0, dtype=np.int64)
            else:
                a = np.asarray(list(r) if not isinstance(r, np.ndarray) else r)
                if a.size == 0:
                    a = np.zeros(0, dtype=np.int64)
                else:
                    a = a.ravel()
                    if a.dtype.kind == "f":
                        if not np.all(np.isfinite(a)) or not np.all(a == np.round(a)):
                            raise ValueError(
                                f"query {q}: reference indices must be integers, got {a}"
                            )
                    elif a.dtype.kind not in "iu":
                        raise ValueError(f"query {q}: reference indices must be integers, got {a}")
                    a = np.unique(a.astype(np.int64))
                    if a[0] < 0 or a[-1] >= n_reference:
                        bad = a[0] if a[0] < 0 else a[-1]
                        raise ValueError(
                            f"query {q}: reference index {bad} is out of range 0..{n_reference - 1}"
                        )
            a.setflags(write=False)
            refs.append(a)
        self._refs: tuple[np.ndarray, ...] = tuple(refs)
        self._n_reference = n_reference
        self._n_query = n_query
        self._mpf = _check_mpf(metres_per_frame)
        self._source = str(source)
        if (reference_positions is None) != (query_positions is None):
            raise ValueError("give both reference_positions and query_positions, or neither")
        self._ref_xy = _positions("reference_positions", reference_positions, n_reference)
        self._qry_xy = _positions("query_positions", query_positions, n_query)

    # -- properties -----------------------------------------------------------------
    @property
    def n_reference(self) -> int:
        """Number of reference frames."""
        return self._n_reference

    @property
    def n_query(self) -> int:
        """Number of query frames."""
        return self._n_query

    @property
    def metres_per_frame(self) -> float | None:
        """Metres between consecutive reference frames, or None if unknown."""
        return self._mpf

    @property
    def reference_positions(self) -> np.ndarray | None:
        """Read-only float64 ``[n_reference, 2]`` positions (metres) of the reference
        frames, or None."""
        return self._ref_xy

    @property
    def query_positions(self) -> np.ndarray | None:
        """Read-only float64 ``[n_query, 2]`` positions (metres) of the query frames, or
        None."""
        return self._qry_xy

    @property
    def has_positions(self) -> bool:
        """True when the frames' positions are known (errors in metres come from them)."""
        return self._ref_xy is not None

    @property
    def source(self) -> str:
        """Description of the origin of the truth."""
        return self._source

    @property
    def references(self) -> tuple[np.ndarray, ...]:
        """Per query (0-based), the sorted int64 array of correct reference indices
        (read-only arrays; empty = no truth)."""
        return self._refs

    @property
    def n_with_truth(self) -> int:
        """Number of queries that have at least one correct reference (the recall
        denominator of single-match precision-recall)."""
        return sum(1 for r in self._refs if r.size)

    def __len__(self) -> int:
        return self._n_query

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, GroundTruth):
            return NotImplemented
        return (
            self._n_reference == other._n_reference
            and self._n_query == other._n_query
            and self._mpf == other._mpf
            and all(
                (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))
                for a, b in ((self._ref_xy, other._ref_xy), (self._qry_xy, other._qry_xy))
            )
            and all(np.array_equal(a, b) for a, b in zip(self._refs, other._refs, strict=False))
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        n_pairs = sum(r.size for r in self._refs)
        src = f", source={self._source!r}" if self._source else ""
        return (
            f"GroundTruth(n_reference={self._n_reference}, n_query={self._n_query}, "
            f"queries_with_truth={self.n_with_truth}, pairs={n_pairs}, "
            f"metres_per_frame={self._mpf}, positions={self.has_positions}{src})"
        )

    # -- queries --------------------------------------------------------------------
    def _q(self, query) -> int:
        if isinstance(query, (bool, np.bool_)) or not isinstance(query, (int, np.integer)):
            raise TypeError(f"query index must be an integer, got {query!r}")
        if not 0 <= query < self._n_query:
            raise IndexError(f"query index {query} out of range 0..{self._n_query - 1}")
        return int(query)

    def _r(self, reference) -> int:
        if isinstance(reference, (bool, np.bool_)) or not isinstance(reference, (int, np.integer)):
            raise TypeError(f"reference index must be an integer, got {reference!r}")
        if not 0 <= reference < self._n_reference:
            raise IndexError(f"reference index {reference} out of range 0..{self._n_reference - 1}")
        return int(reference)

    def is_correct(self, query: int, reference: int) -> bool:
        """True if reference frame ``reference`` is a correct match for query frame
        ``query`` (both 0-based). Raises IndexError if either is out of range."""
        q, r = self._q(query), self._r(reference)
        a = self._refs[q]
        i = int(np.searchsorted(a, r))
        return i < a.size and int(a[i]) == r

    def has_truth(self, query: int) -> bool:
        """True if query ``query`` (0-based) has at least one correct reference."""
        return self._refs[self._q(query)].size > 0

    def queries_with_truth(self) -> np.ndarray:
        """int64 array of the (0-based) queries that have truth, ascending."""
        return np.array([q for q, r in enumerate(self._refs) if r.size], dtype=np.int64)

    def nearest(self, query: int, reference: int) -> float:
        """Distance in reference frames from ``reference`` to the closest correct
        reference of ``query``: ``min |reference - r|`` over the correct ``r`` (0.0 if
        correct); ``inf`` if the query has no truth. Both indices 0-based."""
        q, r = self._q(query), self._r(reference)
        a = self._refs[q]
        if a.size == 0:
            return math.inf
        i = int(np.searchsorted(a, r))
        best = math.inf
        if i < a.size:
            best = float(a[i] - r)
        if i > 0:
            best = min(best, float(r - a[i - 1]))
        return best

    def distance_metres(self, query: int, reference: int) -> float:
        """Localisation error in metres of matching ``query`` to ``reference`` (0-based):
        with positions, the distance between their positions (:meth:`position_distances`);
        otherwise :meth:`nearest` times :attr:`metres_per_frame`. ``inf`` if the query has
        no truth. Raises ValueError when neither positions nor ``metres_per_frame`` are
        known."""
        q, r = self._q(query), self._r(reference)
        if self._ref_xy is not None:
            return float(self.position_distances(np.array([q]), np.array([r]))[0])
        if self._mpf is None:
            raise ValueError("metres_per_frame is unknown for this ground truth")
        return self.nearest(q, r) * self._mpf

    def position_distances(self, queries, references) -> np.ndarray:
        """Distance in metres between the positions of query ``queries[k]`` and reference
        ``references[k]`` (integer arrays of one shape, 0-based): float64 of that shape,
        ``inf`` where the query has no truth, NaN where an index is negative (no match) or
        out of range. Raises ValueError when the ground truth has no positions."""
        if self._ref_xy is None or self._qry_xy is None:
            raise ValueError("this ground truth has no positions")
        q = np.asarray(queries, dtype=np.int64)
        r = np.asarray(references, dtype=np.int64)
        if q.shape != r.shape:
            raise ValueError(f"queries {q.shape} and references {r.shape} must have the same shape")
        ok = (q >= 0) & (q < self._n_query) & (r >= 0) & (r < self._n_reference)
        qq, rr = q[ok], r[ok]
        diff = self._ref_xy[rr] - self._qry_xy[qq]
        # the expression from_positions compares with radius^2
        d = np.sqrt(diff[:, 0] * diff[:, 0] + diff[:, 1] * diff[:, 1])
        has = np.array([a.size > 0 for a in self._refs], dtype=bool)
        out = np.full(q.shape, np.nan)
        out[ok] = np.where(has[qq], d, np.inf)
        return out

    def as_matrix(self) -> np.ndarray:
        """Dense bool ``[n_reference, n_query]`` (rows = reference, columns = query,
        the orientation of the difference matrix): True where the pair is correct."""
        m = np.zeros((self._n_reference, self._n_query), dtype=bool)
        for q, r in enumerate(self._refs):
            if r.size:
                m[r, q] = True
        return m

    def pairs(self) -> np.ndarray:
        """int64 ``[K, 2]`` of all correct ``(query, reference)`` pairs, sorted by query
        then reference (0-based)."""
        parts = [
            np.column_stack([np.full(r.size, q, dtype=np.int64), r])
            for q, r in enumerate(self._refs)
            if r.size
        ]
        if not parts:
            return np.zeros((0, 2), dtype=np.int64)
        return np.concatenate(parts)


def _from_bands(
    n_reference: int,
    n_query: int,
    bands: Iterable[tuple[int, int, int]],
    metres_per_frame: float | None,
    source: str,
) -> GroundTruth:
    """bands: (query, lo, hi) inclusive reference ranges, clipped to the traverse."""
    per_q: list[list[np.ndarray]] = [[] for _ in range(n_query)]
    for q, lo, hi in bands:
        lo = max(int(lo), 0)
        hi = min(int(hi), n_reference - 1)
        if hi >= lo:
            per_q[int(q)].append(np.arange(lo, hi + 1, dtype=np.int64))
    refs = [np.unique(np.concatenate(p)) if p else None for p in per_q]
    return GroundTruth(refs, n_reference, n_query, metres_per_frame, source)


def aligned(
    n_reference: int,
    n_query: int,
    *,
    velocity: float = 1.0,
    offset: float = 0.0,
    metres_per_frame: float | None = None,
) -> GroundTruth:
    """Truth for index-aligned traverses: query ``i`` matches reference ``c = i`` (0-based;
    a query whose ``c`` falls outside the reference traverse has no truth).

    Frame-synchronised recordings such as Nordland (same file name = same place) use
    this; the tolerance of a few frames is applied when matches are evaluated
    (``seqslam_rs.evaluate``, default 2 frames).

    Generalisation: ``c = round_half_up(offset + velocity * i)``, for traverses at a
    constant velocity ratio (``velocity`` reference frames per query frame, see
    :func:`seqslam_rs.camera.velocity_ratio`; > 0) starting ``offset`` reference frames
    in. This is OpenSeqSLAM2's "velocity" ground truth, 0-based.

    Traverses of different lengths are accepted as they are (a query beyond the reference
    has no truth); ``--gt aligned`` of the commands and studies first warns when their
    lengths differ by more than a few percent (:func:`warn_aligned_lengths`).
    """
    n_reference = _check_count("n_reference", n_reference)
    n_query = _check_count("n_query", n_query)
    v = float(velocity)
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"velocity must be a positive number, got {velocity!r}")
    off = float(offset)
    if not math.isfinite(off):
        raise ValueError(f"offset must be a finite number, got {offset!r}")
    centres = _round_half_up(off + v * np.arange(n_query))
    return _from_bands(
        n_reference,
        n_query,
        ((q, c, c) for q, c in enumerate(centres)),
        _check_mpf(metres_per_frame),
        f"aligned(velocity={v:g}, offset={off:g})",
    )


#: Fraction by which the lengths of two traverses given index-aligned truth (``--gt
#: aligned``) may differ before :func:`warn_aligned_lengths` warns: a few frames lost at
#: either end are usual, a different length means another frame rate or another stretch of
#: the route, where "query i is reference i" is wrong.
ALIGNED_LENGTH_SLACK = 0.05


def warn_aligned_lengths(n_reference: int, n_query: int) -> None:
    """Warns (``UserWarning``) when truth that maps query ``i`` onto reference ``i`` is
    used between traverses whose lengths differ by more than :data:`ALIGNED_LENGTH_SLACK`
    of the longer: only the first ``min(n_reference, n_query)`` frames of each are paired."""
    longer, shorter = max(n_reference, n_query), min(n_reference, n_query)
    if longer - shorter <= ALIGNED_LENGTH_SLACK * longer:
        return
    unpaired = (f"queries {shorter}..{n_query - 1} have no truth" if n_query > n_reference
                else f"references {shorter}..{n_reference - 1} are never correct")
    warnings.warn(
        f"aligned ground truth pairs query i with reference i, but the reference has "
        f"{n_reference} frames and the query {n_query} ({(longer - shorter) / longer:.0%} "
        f"apart): {unpaired}. For traverses of the same route at other speeds or frame rates, "
        "give the truth as a file (pairs or correspondences) or from positions",
        UserWarning,
        stacklevel=2,
    )


def from_matrix(
    source,
    n_reference: int,
    n_query: int,
    *,
    metres_per_frame: float | None = None,
) -> GroundTruth:
    """Ground truth from a dense matrix ``[n_reference, n_query]`` (rows = reference,
    columns = query, like the difference matrix).

    Args:
        source (path or array):
            A ``.npy`` file (or ``.npz`` holding exactly one array), or an array. dtype bool,
            or numbers that are all 0, 0.5 or 1 (OpenSeqSLAM2's convention: 1 = match,
            0.5 = inside the tolerance band, 0 = no match). **0.5 counts as correct**, like 1
            (OpenSeqSLAM2's batch path counts it as half a true positive; we do not).
        n_reference, n_query (int):
            Expected traverse lengths. A matrix of shape ``(n_query, n_reference)`` (when the
            two differ) raises ValueError saying it looks transposed (OpenSeqSLAM2's GUI
            built some matrices that way); pass ``matrix.T`` after checking.
        metres_per_frame (float, optional):
            Stored on the result.
    """
    n_reference = _check_count("n_reference", n_reference)
    n_query = _check_count("n_query", n_query)
    desc = "array"
    if isinstance(source, (str, os.PathLike)):
        path = os.fspath(source)
        desc = path
        if not os.path.isfile(path):
            raise FileNotFoundError(f"ground-truth matrix file not found: {path}")
        try:
            loaded = np.load(path, allow_pickle=False)
        except Exception as e:  # noqa: BLE001 - report any numpy load failure uniformly
            raise ValueError(f"{path}: cannot read a numpy array ({e})") from e
        if isinstance(loaded, np.lib.npyio.NpzFile):
            with loaded:
                keys = list(loaded.keys())
                if len(keys) != 1:
                    raise ValueError(
                        f"{path}: an .npz ground truth must hold exactly one array, found {keys}"
                    )
                m = loaded[keys[0]]
        else:
            m = loaded
    else:
        m = np.asarray(source)
    if m.ndim != 2:
        raise ValueError(
            f"{desc}: the ground-truth matrix must be 2-D [n_reference, n_query], "
            f"got shape {m.shape}"
        )
    if m.shape != (n_reference, n_query):
        if n_reference != n_query and m.shape == (n_query, n_reference):
            raise ValueError(
                f"{desc}: the ground-truth matrix has shape {m.shape} = (n_query, n_reference); "
                f"it looks transposed: expected [n_reference, n_query] = "
                f"({n_reference}, {n_query}), "
                "rows = reference, columns = query"
            )
        raise ValueError(
            f"{desc}: the ground-truth matrix has shape {m.shape}, "
            "expected [n_reference, n_query] = "
            f"({n_reference}, {n_query})"
        )
    if m.dtype == bool:
        correct = m
    elif m.dtype.kind in "iuf":
        ok = (m == 0) | (m == 0.5) | (m == 1)
        if not np.all(ok):
            r, q = (int(v) for v in np.argwhere(~ok)[0])
            raise ValueError(
                f"{desc}: ground-truth values must be 0, 0.5 or 1 (or bool); found {m[r, q]!r} at "
                f"reference {r}, query {q}"
            )
        correct = m > 0
    else:
        raise ValueError(f"{desc}: unsupported ground-truth matrix dtype {m.dtype}")
    refs = [np.flatnonzero(correct[:, q]) for q in range(n_query)]
    return GroundTruth(refs, n_reference, n_query, _check_mpf(metres_per_frame), desc)


def from_lists(
    lists: Sequence[Iterable[int] | None] | Mapping[int, Iterable[int]],
    n_reference: int,
    n_query: int | None = None,
    *,
    one_based: bool = False,
    metres_per_frame: float | None = None,
) -> GroundTruth:
    """Ground truth from per-query lists of correct references.

    Args:
        lists (sequence or mapping):
            ``lists[q]`` = iterable of correct reference indices of query ``q`` (empty or
            None = no truth). A sequence has one entry per query (``n_query`` defaults to its
            length); a mapping ``{query: references}`` needs ``n_query`` and gives no truth
            to absent queries.
        n_reference (int):
        n_query (int, optional):
        one_based (bool):
            Query keys (mappings) and reference values are 1-based; default False.
        metres_per_frame (float, optional):

    Raises ``ValueError`` naming the query for an out-of-range or non-integer value.
    """
    n_reference = _check_count("n_reference", n_reference)
    shift = 1 if one_based else 0
    if isinstance(lists, Mapping):
        if n_query is None:
            raise ValueError("from_lists with a mapping needs n_query")
        n_query = _check_count("n_query", n_query)
        items: list[tuple[int, Iterable[int] | None]] = []
        for k, v in lists.items():
            qk = _int_field(str(k), f"query key {k!r}", "query")
            q = qk - shift
            if not 0 <= q < n_query:
                raise _range_error(f"query key {k!r}", "query", qk, n_query, bool(one_based))
            items.append((q, v))
    else:
        seq = list(lists)
        if n_query is None:
            n_query = len(seq)
        n_query = _check_count("n_query", n_query)
        if len(seq) != n_query:
            raise ValueError(f"from_lists got {len(seq)} lists for n_query={n_query}")
        items = [(q, v) for q, v in enumerate(seq)]
    bands = []
    for q, refs in items:
        if refs is None:
            continue
        label = q + shift
        for r_in in (
            np.asarray(list(refs) if not isinstance(refs, np.ndarray) else refs).ravel().tolist()
        ):
            r_raw = _int_field(str(r_in), f"query {label}", "reference")
            r = r_raw - shift
            if not 0 <= r < n_reference:
                raise _range_error(
                    f"query {label}", "reference", r_raw, n_reference, bool(one_based)
                )
            bands.append((q, r, r))
    return _from_bands(n_reference, n_query, bands, _check_mpf(metres_per_frame), "lists")
