"""The candidate search (``Params.candidates``) against its numpy oracle, the exhaustive
search, the command line and Dask; its recall on Nordland."""

from __future__ import annotations

import json

import numpy as np
import oracle
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import seqslam_rs as s
from seqslam_rs.evaluate import evaluate
from seqslam_rs.groundtruth import aligned
from seqslam_rs.params import DEFAULT_CANDIDATES

LEVELS = s.simd_levels()


def _route(n: int, m: int, seed: int, shape=(16, 24)) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    ref = rng.integers(0, 256, (n, *shape), dtype=np.uint8)
    idx = np.clip(np.arange(m) + rng.integers(0, n // 2), 0, n - 1)
    qry = np.clip(ref[idx].astype(int) + rng.integers(-60, 61, (m, *shape)), 0, 255).astype(np.uint8)
    return ref, qry


def _same(a: s.MatchResult, b: s.MatchResult) -> None:
    for k in ("reference_index", "velocity", "score", "ratio", "matched"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(20, 70), m=st.integers(12, 40), k=st.integers(1, 12),
       window=st.sampled_from(["trailing", "centred"]), ds_min=st.sampled_from([0, 3]),
       dtype=st.sampled_from(["uint8", "float32"]), seed=st.integers(0, 2**32 - 1))
def test_matches_the_oracle(n, m, k, window, ds_min, dtype, seed):
    ref, qry = _route(n, m, seed)
    p = s.Params(ds=6, window=window, ds_min=ds_min if window == "trailing" else 0,
                 template_dtype=dtype, candidates=k)
    got = s.match(ref, qry, params=p)
    exhaustive = s.match(ref, qry, params=p.replace(candidates=None), keep_matrices=True)
    _agrees_with_oracle(s.patch_normalise(ref, p), s.patch_normalise(qry, p), p, got, exhaustive)


@settings(max_examples=30, deadline=None)
@given(n=st.integers(20, 60), m=st.integers(12, 30), d=st.integers(1, 70), k=st.integers(1, 8),
       dtype=st.sampled_from(["uint8", "float32"]), seed=st.integers(0, 2**32 - 1))
def test_matches_the_oracle_on_templates_of_any_length(n, m, d, k, dtype, seed):
    # Lengths that are not a multiple of 8 end in a short run (fewer values averaged).
    rng = np.random.default_rng(seed)
    if dtype == "uint8":
        rt = rng.integers(0, 256, (n, d), dtype=np.uint8)
        qt = rng.integers(0, 256, (m, d), dtype=np.uint8)
    else:
        rt = rng.normal(0, 2, (n, d)).astype(np.float32)
        qt = rng.normal(0, 2, (m, d)).astype(np.float32)
    p = s.Params(ds=5, template_dtype=dtype, candidates=k)
    got = s.match_templates(rt, qt, params=p)
    exhaustive = s.match_templates(rt, qt, params=p.replace(candidates=None), keep_matrices=True)
    _agrees_with_oracle(rt, qt, p, got, exhaustive)


def _agrees_with_oracle(rt, qt, p, got, exhaustive) -> None:
    m = qt.shape[0]
    k = p.candidates
    vs = s.trajectories(p)["velocities"]
    sets = oracle.candidate_anchors(rt, qt, p.window, p.ds, vs, p.r_window, k, p.ds_min)
    DD = exhaustive.normalised.astype(np.float64)
    h = p.r_exclude // 2
    for j in range(m):
        best, _, any_valid = oracle.anchor_scores(DD, p.window, p.ds, vs, j, p.score, p.ds_min)
        cand = sets[j]
        if not any_valid or len(cand) == 0 or not np.isfinite(best[cand]).any():
            assert got.reference_index[j] == -1, j
            continue
        a = int(cand[np.argmin(best[cand])])
        assert got.reference_index[j] >= 0, j
        if got.reference_index[j] != a:  # a float tie between two anchors
            assert best[got.reference_index[j]] == pytest.approx(best[a], abs=1e-5), j
            continue
        assert got.score[j] == pytest.approx(best[a], abs=1e-5), j
        others = [b for b in cand if abs(b - a) > h]
        second = min((best[b] for b in others), default=np.inf)
        floor = -np.sqrt(2 * (p.r_window // 2))
        want = 0.0 if not np.isfinite(second) else (best[a] - floor) / (second - floor)
        assert got.ratio[j] == pytest.approx(want, abs=1e-4), j


@pytest.mark.parametrize("level", LEVELS)
@pytest.mark.parametrize("n", [64, 131, 300])
def test_as_many_candidates_as_references_is_exhaustive_at_every_level(level, n):
    ref, qry = _route(n, 90, seed=n)
    want = s.match(ref, qry, simd=level)
    for k in (n, 3 * n):
        got = s.match(ref, qry, simd=level, candidates=k)
        _same(got, want)
        assert got.approximate and not want.approximate


@settings(max_examples=40, deadline=None)
@given(n=st.integers(4, 40), r_window=st.integers(1, 120), level=st.sampled_from(LEVELS),
       seed=st.integers(0, 2**32 - 1))
def test_windows_wider_than_the_references(n, r_window, level, seed):
    # Issue 23, item 9: r_window // 2 >= N panicked in the coarse z-score (an index underflow).
    ref, qry = _route(n, 30, seed)
    p = s.Params(ds=4, r_window=r_window, simd=level)
    want = s.match(ref, qry, params=p)
    _same(s.match(ref, qry, params=p.replace(candidates=n)), want)
    got = s.match(ref, qry, params=p.replace(candidates=1))  # a short list: no panic
    assert len(got) == 30


def test_the_reported_panics_are_results():
    f = np.random.default_rng(0).integers(0, 256, (400, 32, 64), dtype=np.uint8)
    assert len(s.match(f, f, r_window=1000, candidates=20)) == 400
    assert len(s.match(f[:4], f[:30], candidates=20, ds=2)) == 30


def test_a_shortlist_that_misses_degrades_gracefully():
    ref, qry = _route(400, 200, seed=3)
    exhaustive = s.match(ref, qry)
    got = s.match(ref, qry, candidates=1)
    ok = got.reference_index >= 0
    assert ((got.reference_index >= -1) & (got.reference_index < 400)).all()
    assert (np.asarray(got.score)[ok] >= np.asarray(exhaustive.score)[ok]).all()


def test_refused_where_it_cannot_work():
    ref, qry = _route(60, 40, seed=1)
    with pytest.raises(ValueError, match="keep_matrices"):
        s.match(ref, qry, candidates=5, keep_matrices=True)
    with pytest.raises(ValueError, match="candidates"):
        s.Params.preset("openseqslam", candidates=5)
    with pytest.raises(ValueError, match="candidates"):
        s.Params.preset("robust", candidates=5)
    with pytest.raises(ValueError, match="candidates"):
        s.Params(candidates=0)
    with pytest.raises(ValueError, match="candidates"):
        s.match_matrix(np.random.default_rng(0).random((60, 40), dtype=np.float32), candidates=5)
    loc = s.Localizer(params=s.Params(candidates=5))
    with pytest.raises(ValueError, match="candidates"):
        loc.step(ref[0])
    # Templates too long for the coarse sums to stay exact (8 x 65,794 values).
    long = np.zeros((12, 8 * 65_794), dtype=np.uint8)
    with pytest.raises(ValueError, match="candidates.*526344 values"):
        s.match_templates(long, long, candidates=1)


def test_parameters_round_trip_through_toml(tmp_path):
    from seqslam_rs.config import dumps_params, resolve_params

    for p in (s.Params(candidates=12), s.Params()):
        path = tmp_path / "p.toml"
        path.write_text(dumps_params(p))
        assert resolve_params(None, path)[0] == p


def test_cli_candidates(tmp_path, capsys):
    import cv2

    from seqslam_rs.cli import main

    ref, qry = _route(120, 80, seed=5, shape=(32, 64))
    for name, frames in (("ref", ref), ("qry", qry)):
        (tmp_path / name).mkdir()
        for i, f in enumerate(frames):
            cv2.imwrite(str(tmp_path / name / f"{i:04d}.png"), f)
    for extra, k in ((["--candidates"], DEFAULT_CANDIDATES), (["--candidates", "7"], 7)):
        out = tmp_path / f"out{k}"
        code = main(["match", str(tmp_path / "ref"), str(tmp_path / "qry"), "--out", str(out),
                     "--quiet", *extra])
        assert code == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["parameters"]["candidates"] == k
        # 120 references: the command says the exhaustive search would be faster, in one line.
        err = capsys.readouterr().err
        assert f"seqslam-rs: warning: candidates={k}: on 120 references the exhaustive" in err


def test_nordland_recall_within_001_of_exhaustive(nordland):
    summer, winter = nordland
    gt = aligned(len(summer), len(winter))
    exhaustive = evaluate(s.match(summer, winter), gt)
    got = evaluate(s.match(summer, winter, candidates=DEFAULT_CANDIDATES), gt)
    assert got.accept_all.recall >= exhaustive.accept_all.recall - 0.01
    assert got.recall_at_100p.recall >= exhaustive.recall_at_100p.recall - 0.01


def test_warns_where_the_exhaustive_search_is_faster(monkeypatch):
    import warnings

    from seqslam_rs import params
    from seqslam_rs.errors import PerformanceWarning

    # distributed.match: tests/test_distributed.py.
    ref, qry = _route(60, 30, seed=11, shape=(32, 64))
    rt, qt = s.patch_normalise(ref), s.patch_normalise(qry)
    for call in (lambda: s.match(ref, qry, candidates=4), lambda: s.match_templates(rt, qt, candidates=4)):
        with pytest.warns(PerformanceWarning, match=r"candidates=4: on 60 references .*candidates=None"):
            call()
    # No warning for the exhaustive search, nor from the size on which the candidate search pays.
    monkeypatch.setattr(params, "CANDIDATES_PAY_FROM", 60)
    with warnings.catch_warnings():
        warnings.simplefilter("error", PerformanceWarning)
        s.match_templates(rt, qt, candidates=4)
        monkeypatch.setattr(params, "CANDIDATES_PAY_FROM", 61)
        s.match_templates(rt, qt)
