"""Ground truth: which reference frames are correct matches for each query frame.

One internal representation, :class:`GroundTruth`: for every query index ``q``
(0-based, ``0 <= q < n_query``) the sorted array of the correct reference indices
(0-based, ``0 <= r < n_reference``), possibly empty (no truth for that query, e.g. a
place the reference traverse never visited).

Ground truth is by TRAVERSE INDEX: a pair ``(q, r)`` says "query frame ``q`` shows the
same place as reference frame ``r``". It can be given as indices (the loaders below) or
computed from positions (:func:`from_positions`): the correct references of query ``q``
are then every reference frame within ``radius`` metres of it (25 m by default), and the
ground truth keeps both traverses' positions so that errors in metres are measured
between the actual positions (:meth:`GroundTruth.distance_metres`,
:func:`seqslam_rs.evaluate.localisation_error` with ``metres=True``) instead of frames x
:attr:`GroundTruth.metres_per_frame`. Positions ignore heading: a forward and a
backward pass along one street are different places for visual place recognition (the
camera sees the other side of every object) but lie within a few metres of each other, so
:func:`from_positions` counts them as correct. Split such traverses into their passes, or
build the truth from indices, unless you want them counted. Loaders of positions files
(KITTI poses, GPS, x,y CSV) are in :mod:`seqslam_rs.positions`.

The dense form (:meth:`GroundTruth.as_matrix`) has the same orientation as the
difference matrix: bool ``[n_reference, n_query]``, rows = reference, columns = query.

Loaders (all validate indices against the traverse lengths; errors from files name the
file and line):

* :func:`aligned` - index-aligned traverses (query ``i`` ~ reference ``i``, optionally
  with a constant velocity ratio / offset);
* :func:`from_correspondences` - sparse hand-picked ``(query, reference)`` pairs,
  linearly interpolated in between (paper section IV.D);
* :func:`from_csv` - OpenSeqSLAM2 ``query,reference,tolerance`` rows or a list of all
  correct ``query,reference`` pairs, auto-detected;
* :func:`from_matrix` - a dense ``[n_reference, n_query]`` bool or 0/0.5/1 matrix;
* :func:`from_lists` - per-query lists of correct references;
* :func:`from_positions` - every reference within a radius of the query's position.

Every constructor gives the exact truth; the tolerance (frames either side of a correct
reference still counted correct) is set in one place, when matches are evaluated:
``tolerance=`` of :mod:`seqslam_rs.evaluate` (and ``--tolerance`` of the commands), default
:data:`seqslam_rs.evaluate.DEFAULT_TOLERANCE` = 2 frames, 0 for truth from positions.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from typing import Union

import numpy as np

__all__ = [
    "GroundTruth",
    "aligned",
    "from_correspondences",
    "from_csv",
    "from_matrix",
    "from_lists",
    "from_positions",
]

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


class GroundTruth:
    """Correct reference indices for every query index.

    Parameters
    ----------
    references : sequence of length ``n_query``
        ``references[q]`` = the correct reference indices (0-based ints) of query ``q``;
        empty (or ``None``) when the query has no truth. Duplicates are removed and the
        indices sorted.
    n_reference : int
        Number of frames of the reference traverse.
    n_query : int, optional
        Number of frames of the query traverse; default ``len(references)`` (must match).
    metres_per_frame : float, optional
        Mean distance between consecutive REFERENCE frames, in metres, if known; used by
        :meth:`distance_metres` to convert frame errors into metres when there are no
        positions.
    source : str
        Where the truth came from (for messages).
    reference_positions, query_positions : float ``[n_reference, 2]`` and ``[n_query, 2]``, optional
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


# ---------------------------------------------------------------------------------------
# Building from bands
# ---------------------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------------------
# Text tables
# ---------------------------------------------------------------------------------------

_QUERY_NAMES = {"query", "q", "qry", "query_index", "query_idx", "query_id", "queries"}
_REF_NAMES = {
    "reference",
    "ref",
    "r",
    "reference_index",
    "reference_idx",
    "ref_index",
    "ref_idx",
    "reference_id",
    "references",
    "refs",
    "database",
    "db",
}
_TOL_NAMES = {"tolerance", "tol", "tolerances"}


def _split(line: str) -> list[str]:
    if "," in line:
        parts = line.split(",")
    elif ";" in line:
        parts = line.split(";")
    else:
        parts = line.split()
    return [p.strip() for p in parts]


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _read_table(path: str) -> tuple[tuple[int, list[str]] | None, list[tuple[int, list[str]]]]:
    """Rows of a small delimited text file: (``(line_number, header)`` or None,
    ``[(line_number, fields)]``). The header is the first row that is not all numbers,
    lower-cased and unquoted. Blank lines and lines starting with '#' are skipped; line
    numbers are 1-based."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"ground-truth file not found: {path}")
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as e:
        raise ValueError(f"cannot read ground-truth file {path}: {e.strerror or e}") from e
    header: tuple[int, list[str]] | None = None
    rows: list[tuple[int, list[str]]] = []
    # decoded line by line so that a bad byte is reported with its line
    for lineno, raw_bytes in enumerate(data.removeprefix(b"\xef\xbb\xbf").splitlines(), start=1):
        try:
            raw = raw_bytes.decode("utf-8")
        except UnicodeDecodeError as e:
            raise ValueError(
                f"{path}, line {lineno}: expected UTF-8 text, found an invalid byte at "
                f"column {e.start + 1}"
            ) from None
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = _split(line)
        while fields and fields[-1] == "":
            fields.pop()  # trailing delimiter
        if header is None and not rows and not all(_is_number(f) for f in fields):
            header = (lineno, [f.strip().strip('"').strip("'").lower() for f in fields])
            continue
        rows.append((lineno, fields))
    return header, rows


def _int_field(value: str, where: str, column: str) -> int:
    try:
        f = float(value)
    except ValueError:
        raise ValueError(f"{where}: {column} value {value!r} is not a number") from None
    if not math.isfinite(f) or f != math.floor(f):
        raise ValueError(f"{where}: {column} value {value!r} is not an integer index")
    return int(f)


def _columns(
    header: list[str] | None, ncol: int, path: str, allowed: tuple[int, ...]
) -> dict[str, int]:
    """Map column roles ('query', 'reference', optional 'tolerance') to positions."""
    if ncol not in allowed:
        raise ValueError(f"{path}: expected {' or '.join(map(str, allowed))} columns, found {ncol}")
    cols: dict[str, int] = {}
    if header is None:
        cols = {"query": 0, "reference": 1}
        if ncol == 3:
            cols["tolerance"] = 2
        return cols
    if len(header) != ncol:
        raise ValueError(f"{path}: the header has {len(header)} columns but the rows have {ncol}")
    for i, name in enumerate(header):
        name = re.sub(r"\s+", "_", name)
        role = (
            "query"
            if name in _QUERY_NAMES
            else "reference"
            if name in _REF_NAMES
            else "tolerance"
            if name in _TOL_NAMES
            else None
        )
        if role is None or role in cols:
            raise ValueError(
                f"{path}, line 1: cannot interpret header {header!r}: expected the columns "
                "query, reference (and optionally tolerance), in any order"
            )
        cols[role] = i
    if "query" not in cols or "reference" not in cols:
        raise ValueError(f"{path}: the header {header!r} must name a query and a reference column")
    return cols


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


def _parse_pairs(
    rows: Sequence[tuple[str, Sequence]],
    cols: dict[str, int],
    n_reference: int,
    n_query: int,
    one_based: bool,
) -> list[tuple[str, int, int, int | None]]:
    """-> [(where, query0, reference0, tolerance or None)], validated and 0-based."""
    out = []
    shift = 1 if one_based else 0
    ncol = max(cols.values()) + 1
    for where, fields in rows:
        if len(fields) != ncol:
            raise ValueError(f"{where}: expected {ncol} values, found {len(fields)}")
        q_raw = _int_field(str(fields[cols["query"]]), where, "query")
        r_raw = _int_field(str(fields[cols["reference"]]), where, "reference")
        tol = None
        if "tolerance" in cols:
            tol = _int_field(str(fields[cols["tolerance"]]), where, "tolerance")
            if tol < 0:
                raise ValueError(f"{where}: tolerance {tol} must be >= 0")
        q, r = q_raw - shift, r_raw - shift
        if not 0 <= q < n_query:
            raise _range_error(where, "query", q_raw, n_query, one_based)
        if not 0 <= r < n_reference:
            raise _range_error(where, "reference", r_raw, n_reference, one_based)
        out.append((where, q, r, tol))
    return out


def _load_pairs_source(
    source, n_reference: int, n_query: int, one_based: bool, allowed: tuple[int, ...]
) -> tuple[list[tuple[str, int, int, int | None]], str]:
    """Read (query, reference[, tolerance]) rows from a file or an array."""
    if isinstance(source, (str, os.PathLike)):
        path = os.fspath(source)
        header, rows = _read_table(path)
        if not rows:
            raise ValueError(f"{path}: no data rows")
        ncol = len(rows[0][1])
        cols = _columns(None if header is None else header[1], ncol, path, allowed)
        items = [(f"{path}, line {ln}", f) for ln, f in rows]
        return _parse_pairs(items, cols, n_reference, n_query, one_based), path
    a = np.asarray(source)
    if a.ndim != 2 or a.shape[1] not in allowed:
        raise ValueError(
            f"expected an array [K, {' or '.join(map(str, allowed))}] of (query, reference"
            f"{', tolerance' if 3 in allowed else ''}) rows, got shape {a.shape}"
        )
    if a.shape[0] == 0:
        raise ValueError("the array of pairs is empty")
    cols = {"query": 0, "reference": 1}
    if a.shape[1] == 3:
        cols["tolerance"] = 2
    items = [(f"row {i}", list(row)) for i, row in enumerate(a.tolist())]
    return _parse_pairs(items, cols, n_reference, n_query, one_based), "array"


# ---------------------------------------------------------------------------------------
# Loaders
# ---------------------------------------------------------------------------------------


def from_csv(
    path: PathLike,
    n_reference: int,
    n_query: int,
    *,
    one_based: bool = False,
    metres_per_frame: float | None = None,
) -> GroundTruth:
    """Load ground truth from a CSV file, auto-detecting the format.

    Formats (comma-, semicolon- or whitespace-separated; blank lines and ``#`` comments
    skipped; an optional header line naming the columns ``query``, ``reference``
    [, ``tolerance``] in any order - ``q``/``ref``/``tol`` etc. are accepted):

    * **3 columns - OpenSeqSLAM2** ``query,reference,tolerance`` rows: query ``q``
      matches references ``reference - tolerance .. reference + tolerance`` (clipped to
      the traverse); several rows for one query are united.
    * **2 columns - pair list** ``query,reference``: one row per correct pair, e.g. the
      VPR-Bench Corridor file (header ``query,reference``, each query listed with its
      3-5 neighbouring references). For SPARSE pairs to interpolate between, use
      :func:`from_correspondences` instead.

    Parameters
    ----------
    path : str or Path
    n_reference, n_query : int
        Traverse lengths; every index is checked against them.
    one_based : bool
        ``False`` (default): indices in the file are 0-based (Python, VPR-Bench).
        ``True``: 1-based, as written by MATLAB tools such as OpenSeqSLAM2 (its sample
        ``sample_ground_truth.csv`` starts ``1,1,15``); 1 is subtracted on reading.
    metres_per_frame : float, optional
        Stored on the result.

    Queries that appear in no row have no truth. Raises ``FileNotFoundError`` for a
    missing file and ``ValueError`` naming the file and line for a malformed row, a
    non-integer or negative value, or an index out of range (with a hint when the file
    looks 1-based/0-based).
    """
    n_reference = _check_count("n_reference", n_reference)
    n_query = _check_count("n_query", n_query)
    rows, src = _load_pairs_source(os.fspath(path), n_reference, n_query, bool(one_based), (2, 3))
    bands = []
    for _, q, r, t in rows:
        half = t or 0
        bands.append((q, r - half, r + half))
    return _from_bands(n_reference, n_query, bands, _check_mpf(metres_per_frame), src)


def from_correspondences(
    source,
    n_reference: int,
    n_query: int,
    *,
    one_based: bool = False,
    metres_per_frame: float | None = None,
) -> GroundTruth:
    """Ground truth from sparse hand-picked correspondences, interpolated linearly.

    Given pairs ``(q_a, r_a)``, ``(q_b, r_b)`` with consecutive query indices
    ``q_a < q_b`` (after sorting by query), every query ``q_a <= q <= q_b`` gets the
    correct reference ``c = round_half_up(r_a + (r_b - r_a) * (q - q_a) / (q_b - q_a))``, as
    in the paper (section IV.D: frame correspondences picked by hand, interpolated in
    between). Queries before the first or after the last pair have NO truth.

    Parameters
    ----------
    source : path or array
        A CSV with two columns ``query,reference`` (optional header, any order when
        named; ``#`` comments), or an int array ``[K, 2]`` of (query, reference) rows.
    n_reference, n_query : int
        Traverse lengths (indices are validated against them).
    one_based : bool
        Indices in ``source`` are 1-based (MATLAB); default False (0-based).
    metres_per_frame : float, optional
        Stored on the result.

    Raises ``ValueError`` naming the file and line (or array row) for malformed or
    out-of-range values and for two pairs with the same query.
    """
    n_reference = _check_count("n_reference", n_reference)
    n_query = _check_count("n_query", n_query)
    src = os.fspath(source) if isinstance(source, (str, os.PathLike)) else source
    rows, desc = _load_pairs_source(src, n_reference, n_query, bool(one_based), (2,))
    rows = sorted(rows, key=lambda x: x[1])
    for (w1, q1, _, _), (w2, q2, _, _) in zip(rows, rows[1:], strict=False):
        if q1 == q2:
            raise ValueError(f"{w2}: query {q2} already has a correspondence ({w1})")
    bands = []
    if len(rows) == 1:
        _, q, r, _ = rows[0]
        bands.append((q, r, r))
    for (_, qa, ra, _), (_, qb, rb, _) in zip(rows, rows[1:], strict=False):
        qs = np.arange(qa, qb + 1)
        cs = _round_half_up(ra + (rb - ra) * (qs - qa) / (qb - qa))
        bands.extend((int(q), int(c), int(c)) for q, c in zip(qs, cs, strict=False))
    return _from_bands(n_reference, n_query, bands, _check_mpf(metres_per_frame), desc)


def from_matrix(
    source,
    n_reference: int,
    n_query: int,
    *,
    metres_per_frame: float | None = None,
) -> GroundTruth:
    """Ground truth from a dense matrix ``[n_reference, n_query]`` (rows = reference,
    columns = query, like the difference matrix).

    Parameters
    ----------
    source : path or array
        A ``.npy`` file (or ``.npz`` holding exactly one array), or an array. dtype bool,
        or numbers that are all 0, 0.5 or 1 (OpenSeqSLAM2's convention: 1 = match,
        0.5 = inside the tolerance band, 0 = no match). **0.5 counts as correct**, like 1
        (OpenSeqSLAM2's batch path counts it as half a true positive; we do not).
    n_reference, n_query : int
        Expected traverse lengths. A matrix of shape ``(n_query, n_reference)`` (when the
        two differ) raises ValueError saying it looks transposed (OpenSeqSLAM2's GUI
        built some matrices that way); pass ``matrix.T`` after checking.
    metres_per_frame : float, optional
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

    Parameters
    ----------
    lists : sequence or mapping
        ``lists[q]`` = iterable of correct reference indices of query ``q`` (empty or
        None = no truth). A sequence has one entry per query (``n_query`` defaults to its
        length); a mapping ``{query: references}`` needs ``n_query`` and gives no truth
        to absent queries.
    n_reference : int
    n_query : int, optional
    one_based : bool
        Query keys (mappings) and reference values are 1-based; default False.
    metres_per_frame : float, optional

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


# ---------------------------------------------------------------------------------------
# From positions
# ---------------------------------------------------------------------------------------

_CANDIDATES_PER_CHUNK = 1 << 22  # candidate pairs per step: bounds the working memory (~200 MB)


def from_positions(reference_xy, query_xy, radius: float = 25.0) -> GroundTruth:
    """Ground truth from positions: the correct references of query ``q`` are every
    reference ``r`` with ``(x_r - x_q)^2 + (y_r - y_q)^2 <= radius^2`` (float64).

    Parameters
    ----------
    reference_xy, query_xy : float ``[N, 2]`` and ``[M, 2]``
        Positions of every reference and query frame in metres, in ONE planar frame (see
        :mod:`seqslam_rs.positions` for loaders); finite.
    radius : float
        Metres, > 0; 25 m by default, the usual choice for driving datasets.

    The result keeps both position arrays (:attr:`GroundTruth.reference_positions`,
    :attr:`GroundTruth.query_positions`), so errors in metres are distances between them.
    A query with no reference within ``radius`` has no truth. Heading is ignored: see the
    module docstring on forward and backward passes.

    Cost: O((N + M) log N + P) time for P candidate pairs, and bounded memory (no N x M
    matrix): references are bucketed into square cells of side >= ``radius``, so a
    query's neighbours lie in its cell or the 8 around it.
    """
    arrays = []
    for name, xy in (("reference_xy", reference_xy), ("query_xy", query_xy)):
        a = np.asarray(xy, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] == 0:
            raise ValueError(f"{name}: expected float [N, 2] positions in metres, got shape {a.shape}")
        positions = _positions(name, a, a.shape[0])
        assert positions is not None
        arrays.append(positions)
    ref, qry = arrays
    try:
        rad = float(radius)
    except (TypeError, ValueError):
        raise ValueError(f"radius must be a positive number of metres, got {radius!r}") from None
    if not math.isfinite(rad) or rad <= 0:
        raise ValueError(f"radius must be a positive number of metres, got {radius!r}")

    lo = np.minimum(ref.min(axis=0), qry.min(axis=0))
    span = float((np.maximum(ref.max(axis=0), qry.max(axis=0)) - lo).max())
    mag = float(max(np.abs(ref).max(), np.abs(qry).max()))
    # a margin over the radius for the rounding of (x - lo) / cell; at most 2^30 cells per
    # axis so that the cell keys fit int64 whatever the radius
    cell = max(rad * (1 + 1e-6) + 1e-9 * mag, span / 2**30)
    cr = np.floor((ref - lo) / cell).astype(np.int64) + 1  # +1: neighbour -1 stays >= 0
    cq = np.floor((qry - lo) / cell).astype(np.int64) + 1
    ny = int(max(cr[:, 1].max(), cq[:, 1].max())) + 2
    key_r = cr[:, 0] * ny + cr[:, 1]
    order = np.argsort(key_r, kind="stable")
    sorted_keys = key_r[order]
    starts, stops = [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            k = (cq[:, 0] + dx) * ny + (cq[:, 1] + dy)
            starts.append(np.searchsorted(sorted_keys, k, side="left"))
            stops.append(np.searchsorted(sorted_keys, k, side="right"))
    start = np.stack(starts)  # [9, M]: each query's candidates are 9 runs of `order`
    length = np.stack(stops) - start

    m = qry.shape[0]
    r2 = rad * rad
    found_q, found_r = [], []
    per_query = np.cumsum(length.sum(axis=0))
    q0 = 0
    while q0 < m:
        # the largest chunk of queries within the candidate budget (at least one query)
        base = per_query[q0 - 1] if q0 else 0
        q1 = max(q0 + 1, int(np.searchsorted(per_query, base + _CANDIDATES_PER_CHUNK, side="right")))
        ln = length[:, q0:q1].ravel()
        st = start[:, q0:q1].ravel()
        qs = np.tile(np.arange(q0, q1), 9)
        total = int(ln.sum())
        if total:
            first = np.cumsum(ln) - ln
            cand_q = np.repeat(qs, ln)
            cand_r = order[np.repeat(st, ln) + (np.arange(total) - np.repeat(first, ln))]
            dx = ref[cand_r, 0] - qry[cand_q, 0]
            dy = ref[cand_r, 1] - qry[cand_q, 1]
            keep = dx * dx + dy * dy <= r2
            found_q.append(cand_q[keep])
            found_r.append(cand_r[keep])
        q0 = q1
    fq = np.concatenate(found_q) if found_q else np.zeros(0, dtype=np.int64)
    fr = np.concatenate(found_r) if found_r else np.zeros(0, dtype=np.int64)
    srt = np.lexsort((fr, fq))
    fq, fr = fq[srt], fr[srt]
    bounds = np.searchsorted(fq, np.arange(m + 1))
    refs = [fr[bounds[q] : bounds[q + 1]] for q in range(m)]
    return GroundTruth(
        refs,
        ref.shape[0],
        m,
        source=f"from_positions(radius={rad:g} m)",
        reference_positions=ref,
        query_positions=qry,
    )
