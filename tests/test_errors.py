"""One error model: every failure of the core and of Params raises the class of its kind
(seqslam_rs.errors), each a subclass of the built-in a caller would catch anyway."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

import seqslam_rs as s
from seqslam_rs import errors as E


def _frames(n: int, w: int = 8, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, 8, w), dtype=np.uint8)


def test_the_classes_subclass_what_callers_catch():
    for cls in (E.InvalidParameter, E.ShapeError, E.SequenceTooShort, E.UnsupportedInstructionSet):
        assert issubclass(cls, E.UsageError) and issubclass(cls, ValueError)
    assert issubclass(E.OutOfMemory, MemoryError)
    assert issubclass(E.Interrupted, KeyboardInterrupt)


@pytest.mark.parametrize("call, cls", [
    (lambda: s.Params(ds=1), E.InvalidParameter),
    (lambda: s.Params(window="sideways"), E.InvalidParameter),
    (lambda: s.match(_frames(30), _frames(30), ds=2, vmin=-1.0), E.InvalidParameter),
    (lambda: s.match(_frames(30), _frames(30, w=16)), E.ShapeError),
    (lambda: s.match_descriptors(np.ones((20, 4), np.float32), np.ones((20, 5), np.float32)), E.ShapeError),
    (lambda: s.match(_frames(30), _frames(3)), E.SequenceTooShort),
    (lambda: s.match_matrix(np.full((40, 40), np.nan, np.float32)), E.InvalidParameter),
])
def test_each_failure_raises_the_class_of_its_kind(call, cls):
    with pytest.raises(cls) as info:
        call()
    assert type(info.value) is cls


def _with_simd_cap(cap: str, code: str) -> subprocess.CompletedProcess:
    """Runs ``code`` in a fresh interpreter with ``$SEQSLAM_RS_SIMD_MAX=cap`` (read once per
    process, so it cannot be set in this one)."""
    env = {**os.environ, "SEQSLAM_RS_SIMD_MAX": cap}
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          timeout=120)


def test_an_unsupported_instruction_set():
    # $SEQSLAM_RS_SIMD_MAX makes any CPU lack the levels above it, so this runs everywhere.
    code = (
        "import numpy as np, seqslam_rs as s\n"
        "from seqslam_rs import errors as E\n"
        "assert s.simd_levels() == ['scalar'], s.simd_levels()\n"
        "f = np.random.default_rng(0).integers(0, 255, (30, 32, 64), dtype=np.uint8)\n"
        "for level in ('avx2', 'avx512'):\n"
        "    try:\n"
        "        s.match(f, f, simd=level)\n"
        "    except E.UnsupportedInstructionSet as e:\n"
        "        assert level in str(e) and 'scalar' in str(e), e\n"
        "    else:\n"
        "        raise SystemExit(level + ' ran on a scalar-only process')\n"
        "assert len(s.match(f, f, simd='scalar')) == 30\n"
    )
    done = _with_simd_cap("scalar", code)
    assert done.returncode == 0, done.stderr


def test_an_unknown_simd_cap_names_the_variable():
    code = (
        "import numpy as np, seqslam_rs as s\n"
        "f = np.zeros((30, 32, 64), np.uint8)\n"
        "s.match(f, f)\n"
    )
    done = _with_simd_cap("sse9", code)
    assert done.returncode == 1, done.stderr
    assert "SEQSLAM_RS_SIMD_MAX" in done.stderr and "sse9" in done.stderr, done.stderr


def test_an_allocation_that_fails_is_out_of_memory():
    # 2^40 cells of the kept matrices cannot be allocated
    big = np.zeros((1, 1 << 20), np.float32)
    with pytest.raises(MemoryError) as info:
        s.match_descriptors(np.broadcast_to(big, (1 << 20, 1 << 20))[:, :1].copy(),
                            np.ones((1 << 20, 1), np.float32), keep_matrices=True)
    assert isinstance(info.value, E.OutOfMemory)
