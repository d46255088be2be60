"""Parameter files: reading and writing :class:`~seqslam_rs.Params` as TOML.

A parameter file is flat TOML, one ``key = value`` per :class:`~seqslam_rs.Params`
field, plus an optional ``preset`` key naming the preset the other keys override::

    # params.toml
    preset = "paper"
    ds = 20
    vmin = 0.8

Reading uses :mod:`tomllib` (Python 3.11+) or, on Python 3.10, the ``tomli`` package when
it is installed. Writing needs nothing: the format is flat ``key = value``.

Precedence when resolving the parameters of a run (:func:`resolve_params`), lowest first:
the preset (``--preset``, else the file's ``preset`` key, else ``"paper"``), the keys of the
file, then every ``--set key=value`` in order.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import fields
from typing import Any

from .errors import UsageError
from .params import DEFAULT_CANDIDATES, Params

__all__ = [
    "load_toml",
    "dumps_params",
    "parse_value",
    "parse_set",
    "resolve_params",
]


def _toml_module() -> Any:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        try:
            import tomli as tomllib  # type: ignore[no-redef]
        except ModuleNotFoundError:
            raise UsageError(
                "reading TOML needs Python 3.11 or newer, or the tomli package on Python 3.10 "
                "(pip install tomli)"
            ) from None
    return tomllib


def load_toml(path: str | os.PathLike) -> dict[str, Any]:
    """The parsed contents of the TOML file ``path``.

    Raises :class:`UsageError` naming the file when it is missing, unreadable or not
    valid TOML.
    """
    p = os.fspath(path)
    if not os.path.isfile(p):
        what = "is not a regular file" if os.path.exists(p) else "not found"
        raise UsageError(f"parameter file {p} {what}")
    toml = _toml_module()
    try:
        with open(p, "rb") as fh:
            return dict(toml.load(fh))
    except OSError as e:
        raise UsageError(f"cannot read parameter file {p}: {e.strerror or e}") from e
    except toml.TOMLDecodeError as e:
        raise UsageError(f"{p}: invalid TOML: {e}") from e
    except UnicodeDecodeError as e:
        raise UsageError(f"{p}: invalid TOML: not UTF-8 text (byte {e.start})") from None
    except RecursionError:  # tomllib parses nested arrays and tables recursively
        raise UsageError(f"{p}: invalid parameter file: nested too deeply") from None


_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_string(s: str) -> str:
    out = []
    for ch in s:
        code = ord(ch)
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif code < 0x20 or code == 0x7F:
            out.append(f"\\u{code:04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        text = repr(value)
        # repr gives "1e-06" or "0.84"; both are valid TOML floats, and an integral
        # float always carries ".0" (repr(1.0) == "1.0"), so it reads back as a float.
        return text
    if isinstance(value, str):
        return _toml_string(value)
    raise TypeError(f"cannot write {type(value).__name__} {value!r} as a TOML value")


#: The comment written for a field that is ``None``.
_UNSET = {
    "n_threads": "# n_threads = 8   # unset: $SEQSLAM_RS_THREADS or all cores",
    "candidates": f"# candidates = {DEFAULT_CANDIDATES}   # unset: exhaustive search "
                  "(docs/algorithm.md, section 10)",
    "shift_step": "# shift_step = 1   # unset: every shift up to max_shift (docs/algorithm.md, section 2c)",
}


def dumps_params(params: Params, preset: str | None = None) -> str:
    """The full parameter set as flat TOML text, one ``key = value`` per field.

    ``n_threads``, ``candidates`` and ``shift_step`` are written as comments when they are ``None`` (TOML
    has no null). Reading
    the text back with :func:`resolve_params` (or ``Params.from_dict(tomllib.loads(text))``)
    gives parameters equal to ``params``. ``preset`` only names the starting point in the
    header comment: every field is written, so the file does not depend on it.
    """
    lines = [
        "# seqslam_rs parameters (docs/algorithm.md defines every field)",
    ]
    if preset:
        lines.append(f"# started from the {preset!r} preset; every field is listed below")
    lines.append("# use with: seqslam-rs match REF QUERY --config THIS_FILE --out DIR")
    d = params.to_dict()
    for name in (f.name for f in fields(Params)):
        if name not in d:
            lines.append(_UNSET[name])
            continue
        key = name if _BARE_KEY.match(name) else _toml_string(name)
        lines.append(f"{key} = {_toml_value(d[name])}")
    return "\n".join(lines) + "\n"


_INT = re.compile(r"^[+-]?\d+$")


def parse_value(text: str) -> Any:
    """A ``--set`` value: ``true``/``false``, an integer, a float (``1e-6``, ``inf``), a
    quoted string (``"x"`` or ``'x'``), or else the text itself as a string
    (``--set window=centred``)."""
    t = text.strip()
    low = t.lower()
    if low in ("true", "false"):
        return low == "true"
    if _INT.match(t.replace("_", "")):
        return int(t.replace("_", ""))
    try:
        if re.match(r"^[+-]?(\d|\.\d|inf|nan)", low):
            return float(t.replace("_", ""))
    except ValueError:
        pass
    if len(t) >= 2 and t[0] == t[-1] and t[0] in "\"'":
        return t[1:-1]
    return t


def parse_set(item: str) -> tuple[str, Any]:
    """``"key=value"`` -> ``(key, parsed value)``; :class:`UsageError` if there is no ``=``."""
    key, sep, value = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise UsageError(f"--set {item!r}: expected key=value, e.g. --set ds=20")
    return key, parse_value(value)


def resolve_params(
    preset: str | None = None,
    config: str | os.PathLike | Mapping[str, Any] | None = None,
    sets: Iterable[str | tuple[str, Any]] = (),
) -> tuple[Params, str]:
    """The parameters of a run and the name of the preset they start from.

    Args:
        preset: the preset given on the command line (wins over the file's ``preset`` key),
            or ``None``.
        config: a TOML file (or an already parsed dict): ``Params`` fields plus an optional
            ``preset``.
        sets: ``"key=value"`` strings (or ``(key, value)`` pairs) applied last, in order.

    Raises:
        UsageError: an unreadable or invalid file, a malformed ``--set``.
        ValueError: an unknown key or invalid value (from :class:`Params`; the message
            starts with the key).
    """
    data: dict[str, Any] = {}
    source = None
    if config is not None:
        if isinstance(config, Mapping):
            data = dict(config)
        else:
            source = os.fspath(config)
            data = load_toml(source)
    file_preset = data.pop("preset", None)
    if file_preset is not None and not isinstance(file_preset, str):
        raise UsageError(f"preset: expected a preset name string, got {file_preset!r}")
    name = preset or file_preset or "paper"
    try:
        params = Params.from_dict(data, base=Params.preset(name))
    except ValueError as e:
        if source is not None:
            raise ValueError(f"{e} (in {source})") from e
        raise
    changes: dict[str, Any] = {}
    for item in sets:
        key, value = parse_set(item) if isinstance(item, str) else item
        if key == "preset":
            raise UsageError("--set preset=...: use --preset NAME to choose the preset")
        changes[key] = value
    if changes:
        params = params.replace(**changes)
    return params, name
