"""OpenSeqSLAM's own output under Octave (../shared/fixtures, README there) against the
``openseqslam`` preset and tests/openseqslam_numpy.py, query by query: Nordland summer
(reference) -> winter (query), ds = 10, OpenSeqSLAM's ``defaultParameters()``. Skipped with a
reason when ../shared/datasets or the fixture is absent."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from conftest import DATASETS, NORDLAND
from openseqslam_numpy import rgb2gray

import seqslam_rs as s
from seqslam_rs.io import list_images

FIXTURE = DATASETS.parent / "fixtures" / "openseqslam_octave_nordland_summer_winter_ds10.csv"


@pytest.fixture(scope="module")
def octave() -> tuple[np.ndarray, np.ndarray]:
    """The fixture: 0-based reference index int64 [3576] (-1 where Octave gives NaN) and ratio
    float64 [3576] (NaN there), each value as Octave printed it (9 significant digits)."""
    if not FIXTURE.is_file():
        pytest.skip(f"Octave fixture not available: {FIXTURE} is absent (../shared/fixtures)")
    rows = np.loadtxt(FIXTURE, delimiter=",", dtype=np.float64, ndmin=2)
    index = np.nan_to_num(rows[:, 0], nan=0.0).astype(np.int64) - 1  # 1-based, NaN -> -1
    return index, rows[:, 1]


def _read_as_the_fixture(season: str) -> np.ndarray:
    """The fixture README's input: each PNG read by OpenCV (BGR), MATLAB ``rgb2gray`` rounded
    to uint8, natural order, no resize. uint8 [3576, 32, 64]."""
    folder = NORDLAND / season
    if not folder.is_dir():
        pytest.skip(f"Nordland not available: {folder} is absent (../shared/datasets)")
    paths, _, _ = list_images(folder)
    return np.stack([rgb2gray(cv2.imread(p, cv2.IMREAD_COLOR)[..., ::-1]) for p in paths])


def test_openseqslam_preset_reproduces_octave(octave, nordland):
    ref_index, ratio = octave
    summer, winter = _read_as_the_fixture("summer"), _read_as_the_fixture("winter")
    # The library's default loader (docs/results.md, the `nordland` fixture) gives these frames.
    np.testing.assert_array_equal(summer, nordland[0])
    np.testing.assert_array_equal(winter, nordland[1])

    got = s.match(summer, winter, "openseqslam", ds=10)
    assert len(ref_index) == len(winter) == 3576
    np.testing.assert_array_equal(got.reference_index, ref_index)  # all 3576 queries
    assert ((ref_index >= 0) == ~np.isnan(ratio)).all() and (ref_index >= 0).sum() == 3566
    np.testing.assert_array_equal(np.isnan(got.ratio), np.isnan(ratio))
    # OpenSeqSLAM divides the two single-precision scores in double; the preset returns that
    # quotient rounded to float32 (half an ulp, 2^-24 relative) and Octave printed 9 significant
    # digits (5e-9 relative): measured max 5.7e-8.
    has = ~np.isnan(ratio)
    np.testing.assert_allclose(got.ratio[has], ratio[has], rtol=2.0**-24 + 5e-9, atol=0)
    # The float32 nearest Octave's printed value is the preset's on 3558 of 3566 queries; on
    # the other 8 the double quotient lies within the print's rounding of a float32 midpoint,
    # so the printed decimal rounds to the neighbouring float32 (tests/openseqslam_numpy.py,
    # which keeps the double quotient, reproduces all 9 printed digits on every query).
    assert int((got.ratio[has] == ratio[has].astype(np.float32)).sum()) == 3558


def test_numpy_transcription_reproduces_octave_digit_for_digit(octave, nordland_openseqslam_numpy):
    ref_index, ratio = octave
    want = nordland_openseqslam_numpy
    np.testing.assert_array_equal(want["reference_index"], ref_index)
    printed = np.array([float(f"{r:.9g}") for r in want["ratio"]])  # Octave's print of a double
    np.testing.assert_array_equal(printed, ratio)  # NaN where Octave has NaN, all 3566 others
