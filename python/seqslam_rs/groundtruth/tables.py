"""Ground truth from small text tables: OpenSeqSLAM2 and VPR-Bench CSVs, sparse
correspondences interpolated between hand-picked pairs."""

from __future__ import annotations

import os
import re
from collections.abc import Sequence

import numpy as np

from .truth import (
    GroundTruth,
    PathLike,
    _check_count,
    _check_mpf,
    _from_bands,
    _int_field,
    _range_error,
    _round_half_up,
)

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

    Args:
        path (str or Path):
        n_reference, n_query (int):
            Traverse lengths; every index is checked against them.
        one_based (bool):
            ``False`` (default): indices in the file are 0-based (Python, VPR-Bench).
            ``True``: 1-based, as written by MATLAB tools such as OpenSeqSLAM2 (its sample
            ``sample_ground_truth.csv`` starts ``1,1,15``); 1 is subtracted on reading.
        metres_per_frame (float, optional):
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

    Args:
        source (path or array):
            A CSV with two columns ``query,reference`` (optional header, any order when
            named; ``#`` comments), or an int array ``[K, 2]`` of (query, reference) rows.
        n_reference, n_query (int):
            Traverse lengths (indices are validated against them).
        one_based (bool):
            Indices in ``source`` are 1-based (MATLAB); default False (0-based).
        metres_per_frame (float, optional):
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
