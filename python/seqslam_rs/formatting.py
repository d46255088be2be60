"""Numbers and JSON as every output of seqslam_rs writes them (commands, studies, pages).

* :func:`json_value` / :func:`dumps_json` / :func:`write_json`: JSON has no NaN or
  infinity, so every non-finite number is written as ``null`` (a missing value: no match,
  no ground truth, nothing accepted); numpy scalars and arrays become plain numbers and
  lists, paths strings. ``summary.json`` and ``results.json`` follow the same rules.
* :func:`fraction` (``0.876``) and :func:`percent` (``87.6%``) format a fraction in
  ``[0, 1]``; :func:`number` any number with a fixed number of decimals. A missing value
  (None or NaN) is ``n/a`` in all three.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["MISSING", "json_value", "dumps_json", "write_json", "fraction", "percent", "number"]

#: How a missing value (None, NaN) is printed.
MISSING = "n/a"

# a list of scalars on one line: "[1, 2.5, null]"
_FLAT_LIST = re.compile(r"\[((?:\s*(?:-?[0-9][0-9.eE+-]*|null|true|false|\"[^\"\[\]{}]*\"),?)+)\s*\]")


def json_value(x: Any) -> Any:
    """A JSON-ready copy of ``x``: mappings (string keys), lists, tuples and arrays as
    lists, numpy scalars as Python numbers, non-finite floats as None, paths as strings."""
    if isinstance(x, Mapping):
        return {str(k): json_value(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_value(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_value(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        f = float(x)
        return f if math.isfinite(f) else None
    if isinstance(x, os.PathLike):
        return os.fspath(x)
    return x


def _flat(m: re.Match) -> str:
    return "[" + ", ".join(p.strip() for p in m.group(1).split(",")) + "]"


def dumps_json(x: Any) -> str:
    """``x`` as indented JSON (:func:`json_value`), lists of scalars on one line, with a
    final newline."""
    text = json.dumps(json_value(x), indent=2, ensure_ascii=False, allow_nan=False)
    return _FLAT_LIST.sub(_flat, text) + "\n"


def write_json(path: str | os.PathLike, x: Any) -> None:
    """Writes :func:`dumps_json` of ``x`` to ``path`` (UTF-8)."""
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(dumps_json(x))


def _missing(v: Any) -> bool:
    return v is None or (isinstance(v, (float, np.floating)) and math.isnan(v))


def fraction(v: float | None, digits: int = 3) -> str:
    """A fraction as a decimal: ``0.876``; ``n/a`` when missing."""
    return MISSING if _missing(v) else f"{float(v):.{digits}f}"  # type: ignore[arg-type]


def percent(v: float | None, digits: int = 1) -> str:
    """A fraction as a percentage: ``87.6%``; ``n/a`` when missing."""
    return MISSING if _missing(v) else f"{100 * float(v):.{digits}f}%"  # type: ignore[arg-type]


def number(v: Any, digits: int = 3) -> str:
    """A table cell: integers and booleans as they are, floats with ``digits`` decimals,
    ``inf``/``-inf``, ``n/a`` when missing, anything else as ``str``."""
    if _missing(v):
        return MISSING
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:.{digits}f}"
    return str(v)
