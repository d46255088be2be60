"""Shared fixtures: the real datasets in ../shared (skipped with a reason when absent)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

# The oracles live beside the tests as plain modules.
sys.path.insert(0, str(Path(__file__).resolve().parent))

DATASETS = Path(__file__).resolve().parents[1].parent / "shared" / "datasets"
NORDLAND = DATASETS / "nordland-trimmed"


def _nordland(season: str) -> np.ndarray:
    from seqslam_rs.camera import Preprocess
    from seqslam_rs.io import load_folder

    folder = NORDLAND / season
    if not folder.is_dir():
        pytest.skip(f"Nordland not available: {folder} is absent (../shared/datasets)")
    return load_folder(folder, Preprocess(size=(64, 32)), progress=False).frames


@pytest.fixture(scope="session")
def nordland() -> tuple[np.ndarray, np.ndarray]:
    """Nordland summer (reference) and winter (query): uint8 [3576, 32, 64] each."""
    return _nordland("summer"), _nordland("winter")


@pytest.fixture(scope="session")
def nordland_openseqslam_numpy(nordland) -> dict:
    """tests/openseqslam_numpy.py on Nordland summer -> winter, ds = 10 (about 20 s, so once
    per session): the dict of :func:`openseqslam_numpy.openseqslam`."""
    import openseqslam_numpy

    summer, winter = nordland
    return openseqslam_numpy.openseqslam(summer, winter, ds=10)
