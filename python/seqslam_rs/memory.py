"""Memory budgets of the blocked pipeline: sizes such as ``"512MiB"``, the machine's
available memory, and the default budget."""

from __future__ import annotations

import os
import re
from fractions import Fraction

import numpy as np

__all__ = ["parse_size", "available_memory", "default_budget", "resolve_budget", "format_size"]

_UNITS = {
    "": 1, "b": 1,
    "k": 10**3, "kb": 10**3, "kib": 2**10,
    "m": 10**6, "mb": 10**6, "mib": 2**20,
    "g": 10**9, "gb": 10**9, "gib": 2**30,
    "t": 10**12, "tb": 10**12, "tib": 2**40,
}  # fmt: skip
_SIZE = re.compile(r"^\s*([0-9]+(?:\.[0-9]*)?|\.[0-9]+)\s*([a-zA-Z]*)\s*$")

#: The largest size accepted, bytes (the core counts in 64-bit words).
MAX_SIZE = 2**63 - 1
#: The default budget is this fraction of the available memory ...
DEFAULT_FRACTION = 0.25
#: ... and at most this many bytes: larger blocks are not faster (docs/algorithm.md), and
#: a 100,000 x 100,000 route then stays within 2 GiB of resident memory.
DEFAULT_CAP = 2**30


def parse_size(value: int | str, name: str = "max_memory") -> int:
    """Bytes from an int or a string such as ``"512MiB"``, ``"2 GB"``, ``"1.5GiB"``.

    Raises:
        ValueError / TypeError naming ``name`` for anything else (negative, zero, unknown unit).
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer, str)):
        raise TypeError(f"{name}: expected bytes as an int or a string such as '512MiB', got {value!r}")
    if not isinstance(value, str):
        n = int(value)
    else:
        m = _SIZE.match(value)
        unit = m.group(2).lower() if m else None
        if m is None or unit not in _UNITS:
            raise ValueError(
                f"{name}: expected a size such as '512MiB', '2GB' or 1000000 (bytes), got {value!r}"
            )
        # Exact (a Fraction, not a float): "9223372036854775807" is 2^63 - 1, not 2^63.
        x = Fraction(m.group(1)) * _UNITS[unit]
        if x > MAX_SIZE:
            raise ValueError(f"{name}: expected a size of at most 2^63 - 1 bytes, got {value!r:.60}")
        n = int(x)
    if not 0 < n <= MAX_SIZE:
        raise ValueError(f"{name}: expected a size of 1 byte to 2^63 - 1 bytes, got {value!r:.60}")
    return n


def available_memory() -> int:
    """Bytes of memory available to new allocations (``MemAvailable`` on Linux)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 4 * 2**30


def default_budget() -> int:
    """A quarter of the available memory, at most 1 GiB."""
    return int(min(DEFAULT_CAP, available_memory() * DEFAULT_FRACTION))


def resolve_budget(max_memory: int | str | None) -> int:
    """``max_memory`` in bytes, or the default budget when ``None``."""
    return default_budget() if max_memory is None else parse_size(max_memory)


def format_size(n: float) -> str:
    """``n`` bytes as MiB or GiB with two decimals."""
    return f"{n / 2**30:.2f} GiB" if n >= 2**30 else f"{n / 2**20:.1f} MiB"
