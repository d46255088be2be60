"""benches/bench.py reports every numpy baseline it lists: one that cannot run here is said
so in the table, not dropped."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benches"))
import bench  # noqa: E402


@pytest.mark.parametrize("scipy", [True, False])
def test_sad_row_names_every_numpy_method(monkeypatch, scipy):
    if scipy:
        pytest.importorskip("scipy")
    else:
        find_spec = importlib.util.find_spec
        monkeypatch.setattr(
            importlib.util, "find_spec", lambda name, *a: None if name == "scipy" else find_spec(name, *a)
        )
    rt, qt = bench.route(60, 0)
    rec = bench.bench_sad(rt, qt, skip_numpy=False)
    assert set(rec["numpy_methods"]) == set(bench.ref.SAD_METHODS)
    machine = {"cpu": "test", "cores": 1, "simd": ["scalar"], "commit": "0", "blas_threads": 1}
    table = bench.markdown({"command": "test", "date": "today", "machine": machine, "batch": [rec]})
    row = next(line for line in table.splitlines() if line.startswith("| difference matrix"))
    if scipy:
        assert "numpy cdist " in row and "not run" not in row
    else:
        assert rec["numpy_methods"]["cdist"] == {"not_run": "scipy not installed"}
        assert rec["numpy_method"] in ("rows", "levels")  # the baseline is one that ran
        assert "numpy cdist not run: scipy not installed" in row
    assert "numpy rows " in row and "numpy levels " in row
