"""The paper and openseqslam presets are unchanged bit for bit by the robust preset's
components (issue 13): SHA-256 digests of every per-query field, computed with the build of
commit a637e85 (before the components existed), on random frames and on Nordland."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

import seqslam_rs as s

FIELDS = ("reference_index", "velocity", "score", "ratio", "matched")
#: (preset, template_dtype) -> (digest on the random frames, digest on Nordland), a637e85.
WANT = {
    ("paper", "uint8"): ("98e2800bf297d0e5", "2d3366e361344e25"),
    ("paper", "float32"): ("8c3b582035846a70", "999b8b7f80360ac4"),
    ("openseqslam", "uint8"): ("fb2c202e92ea37da", "59b2a0724d0a0ec9"),
}


def _digest(r: s.MatchResult) -> str:
    h = hashlib.sha256()
    for f in FIELDS:
        h.update(np.ascontiguousarray(getattr(r, f)).tobytes())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("preset, dtype", sorted(WANT))
def test_presets_unchanged_on_random_frames(preset, dtype):
    rng = np.random.default_rng(13)
    ref = rng.integers(0, 256, (300, 32, 64), dtype=np.uint8)
    qry = np.clip(ref.astype(int) + rng.integers(-60, 60, ref.shape), 0, 255).astype(np.uint8)
    r = s.match(ref, qry, params=s.Params.preset(preset, template_dtype=dtype))
    assert _digest(r) == WANT[preset, dtype][0]


@pytest.mark.parametrize("preset, dtype", sorted(WANT))
def test_presets_unchanged_on_nordland(nordland, preset, dtype):
    summer, winter = nordland
    r = s.match(summer, winter, params=s.Params.preset(preset, template_dtype=dtype))
    assert _digest(r) == WANT[preset, dtype][1]
