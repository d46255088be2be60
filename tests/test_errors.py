"""One error model: every failure of the core and of Params raises the class of its kind
(seqslam_rs.errors), each a subclass of the built-in a caller would catch anyway."""

from __future__ import annotations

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


def test_an_unsupported_instruction_set():
    missing = [lvl for lvl in ("avx2", "avx512") if lvl not in s.simd_levels()]
    if not missing:
        pytest.skip("this CPU has every SIMD level")
    with pytest.raises(E.UnsupportedInstructionSet):
        s.match(_frames(30), _frames(30), simd=missing[0])


def test_an_allocation_that_fails_is_out_of_memory():
    # 2^40 cells of the kept matrices cannot be allocated
    big = np.zeros((1, 1 << 20), np.float32)
    with pytest.raises(MemoryError) as info:
        s.match_descriptors(np.broadcast_to(big, (1 << 20, 1 << 20))[:, :1].copy(),
                            np.ones((1 << 20, 1), np.float32), keep_matrices=True)
    assert isinstance(info.value, E.OutOfMemory)
