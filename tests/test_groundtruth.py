"""Tests for seqslam_rs.groundtruth: the GroundTruth representation and its loaders."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from seqslam_rs import groundtruth as G
from seqslam_rs.groundtruth import (
    GroundTruth,
    aligned,
    from_correspondences,
    from_csv,
    from_lists,
    from_matrix,
    from_positions,
)

DATASETS = Path(__file__).resolve().parents[1].parent / "shared" / "datasets"


def refs(gt: GroundTruth, q: int) -> list:
    return gt.references[q].tolist()


# ---------------------------------------------------------------------------------------
# GroundTruth
# ---------------------------------------------------------------------------------------


def test_groundtruth_methods():
    gt = GroundTruth([[3, 1, 2, 2], [], None, [7]], n_reference=8, metres_per_frame=2.5)
    assert gt.n_query == 4 and gt.n_reference == 8 and len(gt) == 4
    assert refs(gt, 0) == [1, 2, 3] and gt.references[0].dtype == np.int64
    assert gt.is_correct(0, 2) and not gt.is_correct(0, 4) and not gt.is_correct(1, 0)
    assert gt.has_truth(0) and not gt.has_truth(1) and not gt.has_truth(2) and gt.has_truth(3)
    assert gt.n_with_truth == 2
    assert gt.queries_with_truth().tolist() == [0, 3]
    assert gt.nearest(0, 2) == 0.0
    assert gt.nearest(0, 6) == 3.0
    assert gt.nearest(0, 0) == 1.0
    assert gt.nearest(3, 0) == 7.0
    assert math.isinf(gt.nearest(1, 3))
    assert gt.distance_metres(0, 6) == 7.5
    assert gt.pairs().tolist() == [[0, 1], [0, 2], [0, 3], [3, 7]]
    m = gt.as_matrix()
    assert m.shape == (8, 4) and m.dtype == bool  # rows reference, columns query
    assert m[1:4, 0].all() and m[7, 3] and m.sum() == 4
    with pytest.raises(IndexError):
        gt.is_correct(4, 0)
    with pytest.raises(IndexError):
        gt.nearest(0, 8)
    with pytest.raises(IndexError):
        gt.has_truth(-1)
    with pytest.raises(ValueError, match="metres_per_frame"):
        aligned(3, 3).distance_metres(0, 0)
    assert "n_reference=8" in repr(gt)


def test_groundtruth_read_only_and_equality():
    gt = GroundTruth([[0, 1]], 3)
    with pytest.raises(ValueError):
        gt.references[0][0] = 2
    assert gt == GroundTruth([np.array([1, 0])], 3)
    assert gt != GroundTruth([[0]], 3)


def test_groundtruth_validation():
    with pytest.raises(ValueError, match="out of range"):
        GroundTruth([[5]], 5)
    with pytest.raises(ValueError, match="out of range"):
        GroundTruth([[-1]], 5)
    with pytest.raises(ValueError, match="integers"):
        GroundTruth([[1.5]], 5)
    with pytest.raises(ValueError, match="n_query"):
        GroundTruth([[1]], 5, n_query=2)
    with pytest.raises(ValueError, match="n_reference"):
        GroundTruth([[1]], 0)


# ---------------------------------------------------------------------------------------
# aligned
# ---------------------------------------------------------------------------------------


def test_aligned():
    gt = aligned(10, 12)
    assert refs(gt, 0) == [0] and refs(gt, 5) == [5] and refs(gt, 9) == [9]
    assert not gt.has_truth(10) and not gt.has_truth(11)  # beyond the reference traverse
    half = aligned(10, 20, velocity=0.5)  # reference advances 0.5 per query frame
    assert [int(half.references[q][0]) for q in range(6)] == [0, 1, 1, 2, 2, 3]  # half up
    off = aligned(10, 5, offset=3)
    assert refs(off, 0) == [3]
    with pytest.raises(TypeError):
        aligned(5, 5, 1)  # the tolerance is an argument of the evaluation, not of the truth
    with pytest.raises(ValueError, match="velocity"):
        aligned(5, 5, velocity=0)


def test_aligned_lengths_that_differ_are_warned_about():
    import warnings

    with pytest.warns(UserWarning, match=r"200 frames and the query 1001 \(80% apart\): "
                      r"queries 200\.\.1000 have no truth"):
        G.warn_aligned_lengths(200, 1001)
    with pytest.warns(UserWarning, match=r"references 90\.\.99 are never correct"):
        G.warn_aligned_lengths(100, 90)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        G.warn_aligned_lengths(100, 95)  # 5%: a few frames lost at an end
        G.warn_aligned_lengths(100, 100)


# ---------------------------------------------------------------------------------------
# from_correspondences
# ---------------------------------------------------------------------------------------


def test_correspondences_interpolation_array():
    gt = from_correspondences(np.array([[2, 0], [12, 20], [14, 21]]), 30, 20)
    assert not gt.has_truth(0) and not gt.has_truth(1)  # before the first pair
    assert refs(gt, 2) == [0]
    assert refs(gt, 7) == [10]
    assert refs(gt, 3) == [2]
    assert refs(gt, 12) == [20]
    assert refs(gt, 13) == [21]  # 20.5 -> 21 (half up)
    assert refs(gt, 14) == [21]
    assert not gt.has_truth(15)  # after the last pair
    diag = from_correspondences([[0, 0], [4, 4]], 10, 5)
    assert [refs(diag, q) for q in range(5)] == [[0], [1], [2], [3], [4]]


def test_correspondences_csv_unsorted_header_one_based(tmp_path):
    f = tmp_path / "pairs.csv"
    f.write_text("# hand-picked\nreference,query\n21,11\n1,1\n\n")
    gt = from_correspondences(f, 30, 20, one_based=True)  # header names reverse the columns
    assert refs(gt, 0) == [0] and refs(gt, 10) == [20] and refs(gt, 5) == [10]
    assert gt.source == str(f)


def test_correspondences_errors(tmp_path):
    f = tmp_path / "dup.csv"
    f.write_text("query,reference\n0,0\n5,5\n5,6\n")
    with pytest.raises(ValueError, match=r"dup\.csv, line 4.*query 5"):
        from_correspondences(f, 10, 10)
    f2 = tmp_path / "range.csv"
    f2.write_text("0,0\n3,10\n")
    with pytest.raises(ValueError, match=r"range\.csv, line 2.*reference index 10.*one_based"):
        from_correspondences(f2, 10, 10)
    with pytest.raises(ValueError, match="row 1"):
        from_correspondences([[0, 0], [3, -1]], 10, 10)
    with pytest.raises(ValueError, match="columns"):
        from_correspondences(_write(tmp_path / "three.csv", "0,0,1\n"), 10, 10)


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


# ---------------------------------------------------------------------------------------
# from_csv
# ---------------------------------------------------------------------------------------


def test_csv_oss2_three_columns_one_based(tmp_path):
    f = _write(tmp_path / "sample_ground_truth.csv", "1,1,2\n3,10,1\n3,5,0\n")
    gt = from_csv(f, 10, 4, one_based=True)
    assert refs(gt, 0) == [0, 1, 2]
    assert refs(gt, 2) == [4, 8, 9]  # two rows united; band clipped at the end
    assert not gt.has_truth(1) and not gt.has_truth(3)


def test_csv_oss2_zero_based_hint(tmp_path):
    f = _write(tmp_path / "gt.csv", "0,0,1\n")
    with pytest.raises(ValueError, match=r"gt\.csv, line 1.*0-based"):
        from_csv(f, 5, 5, one_based=True)


def test_csv_pair_list_with_header(tmp_path):
    f = _write(tmp_path / "pairs.csv", "query,reference\n0,0\n0,1\n2,3\n")
    gt = from_csv(f, 5, 3)
    assert refs(gt, 0) == [0, 1] and not gt.has_truth(1) and refs(gt, 2) == [3]


@pytest.mark.parametrize(
    "text",
    ["reference;query;tol\n4;1;0\n", "q ref\n1 4\n", "\ufeffQuery, Reference\n1, 4\n", "1\t4\n"],
)
def test_csv_delimiters_and_headers(tmp_path, text):
    gt = from_csv(_write(tmp_path / "g.csv", text), 6, 3)
    assert refs(gt, 1) == [4] and gt.n_with_truth == 1


@pytest.mark.parametrize(
    "text, pattern",
    [
        ("query,reference\n0,1\n1,2.5\n", r"line 3.*not an integer"),
        ("query,reference\n0,x\n", r"line 2.*not a number"),
        ("0,1\n1,2,3\n", r"line 2.*expected 2 values"),
        ("a,b\n0,1\n", r"line 1.*header"),
        ("0,1\n5,1\n", r"line 2.*query index 5"),
        ("0,1,-2\n", r"line 1.*tolerance"),
        ("0\n", r"columns"),
        ("# only a comment\n", r"no data rows"),
    ],
)
def test_csv_errors_name_file_and_line(tmp_path, text, pattern):
    f = _write(tmp_path / "bad_gt.csv", text)
    with pytest.raises(ValueError, match=pattern) as exc:
        from_csv(f, 5, 5)
    assert "bad_gt.csv" in str(exc.value)


def test_csv_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.csv"):
        from_csv(tmp_path / "nope.csv", 5, 5)


# ---------------------------------------------------------------------------------------
# from_matrix
# ---------------------------------------------------------------------------------------


def test_matrix_bool_and_half_values(tmp_path):
    m = np.zeros((6, 4))
    m[1, 0] = 1
    m[2, 0] = 0.5  # tolerance band: counts as correct
    m[5, 3] = 0.5
    gt = from_matrix(m, 6, 4)
    assert refs(gt, 0) == [1, 2] and refs(gt, 3) == [5] and not gt.has_truth(1)
    np.testing.assert_array_equal(gt.as_matrix(), m > 0)
    np.save(tmp_path / "gt.npy", m > 0)
    assert from_matrix(tmp_path / "gt.npy", 6, 4) == gt
    np.savez(tmp_path / "gt.npz", x=m)
    assert from_matrix(str(tmp_path / "gt.npz"), 6, 4) == gt


def test_matrix_orientation_checks(tmp_path):
    m = np.zeros((6, 4), bool)
    with pytest.raises(ValueError, match="transposed"):
        from_matrix(m.T, 6, 4)
    np.save(tmp_path / "t.npy", m.T)
    with pytest.raises(ValueError, match=r"t\.npy.*transposed"):
        from_matrix(tmp_path / "t.npy", 6, 4)
    with pytest.raises(ValueError, match="expected"):
        from_matrix(np.zeros((5, 5)), 6, 4)
    with pytest.raises(ValueError, match="2-D"):
        from_matrix(np.zeros(6), 6, 4)


def test_matrix_bad_values(tmp_path):
    m = np.zeros((3, 3))
    m[2, 1] = 0.7
    with pytest.raises(ValueError, match=r"0\.7.*reference 2, query 1"):
        from_matrix(m, 3, 3)
    m[2, 1] = np.nan
    with pytest.raises(ValueError, match="0, 0.5 or 1"):
        from_matrix(m, 3, 3)
    (tmp_path / "junk.npy").write_bytes(b"not numpy")
    with pytest.raises(ValueError, match="junk.npy"):
        from_matrix(tmp_path / "junk.npy", 3, 3)


# ---------------------------------------------------------------------------------------
# from_lists
# ---------------------------------------------------------------------------------------


def test_lists_sequence_mapping_one_based():
    gt = from_lists([[0, 1], [], None, np.array([4])], 5)
    assert gt.n_query == 4 and refs(gt, 0) == [0, 1] and not gt.has_truth(2)
    gm = from_lists({0: [0, 1], 3: [4]}, 5, 4)
    assert gm == gt
    g1 = from_lists({1: [1, 2], 4: [5]}, 5, 4, one_based=True)
    assert g1 == gt


def test_lists_errors():
    with pytest.raises(ValueError, match=r"query 1.*reference index 5"):
        from_lists([[0], [5]], 5)
    with pytest.raises(ValueError, match="n_query"):
        from_lists({0: [1]}, 5)
    with pytest.raises(ValueError, match="query"):
        from_lists({7: [1]}, 5, 4)
    with pytest.raises(ValueError, match="lists"):
        from_lists([[0]], 5, 3)
    with pytest.raises(ValueError, match="integer"):
        from_lists([[0.5]], 5)


# ---------------------------------------------------------------------------------------
# Properties
# ---------------------------------------------------------------------------------------


@st.composite
def truth(draw):
    n_ref = draw(st.integers(1, 25))
    n_q = draw(st.integers(1, 25))
    lists = [draw(st.lists(st.integers(0, n_ref - 1), max_size=5)) for _ in range(n_q)]
    return n_ref, n_q, lists


@settings(max_examples=80, deadline=None)
@given(truth(), st.data())
def test_representations_agree(t, data):
    n_ref, n_q, lists = t
    gt = from_lists(lists, n_ref)
    m = gt.as_matrix()
    assert m.shape == (n_ref, n_q)
    assert from_matrix(m, n_ref, n_q) == gt
    assert from_matrix(m.astype(np.float64), n_ref, n_q) == gt
    pairs = gt.pairs()
    if len(pairs):
        assert from_lists({}, n_ref, n_q) != gt
    q = data.draw(st.integers(0, n_q - 1))
    r = data.draw(st.integers(0, n_ref - 1))
    assert gt.is_correct(q, r) == (r in lists[q]) == bool(m[r, q])
    expected = min((abs(r - x) for x in lists[q]), default=math.inf)
    assert gt.nearest(q, r) == expected


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 40), st.integers(2, 40), st.integers(-1, 1))
def test_csv_pairs_round_trip(tmp_path_factory, n_ref, n_q, offset):
    gt = aligned(n_ref, n_q, offset=offset)
    f = tmp_path_factory.mktemp("rt") / "pairs.csv"
    lines = ["query,reference"] + [f"{q},{r}" for q, r in gt.pairs().tolist()]
    f.write_text("\n".join(lines) + "\n")
    assert from_csv(f, n_ref, n_q) == gt


# ---------------------------------------------------------------------------------------
# From positions
# ---------------------------------------------------------------------------------------


def _brute_force(ref: np.ndarray, qry: np.ndarray, radius: float) -> list[list[int]]:
    """The N x M oracle: every reference within radius (squared distances, float64)."""
    dx = ref[:, None, 0] - qry[None, :, 0]
    dy = ref[:, None, 1] - qry[None, :, 1]
    within = dx * dx + dy * dy <= radius * radius
    return [np.flatnonzero(within[:, q]).tolist() for q in range(qry.shape[0])]


def _random_route(rng, n):
    """A random walk with uneven steps (0-20 m) and turns, metres."""
    heading = np.cumsum(rng.normal(0, 0.3, n))
    step = rng.uniform(0, 20, n)
    return np.cumsum(np.column_stack([step * np.cos(heading), step * np.sin(heading)]), axis=0)


@pytest.mark.parametrize("seed", range(6))
def test_from_positions_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    ref = _random_route(rng, int(rng.integers(50, 400))) + rng.uniform(-1e6, 1e6, 2)
    # the query revisits part of the route with lateral noise, then leaves it
    m = int(rng.integers(30, 300))
    start = int(rng.integers(0, ref.shape[0] // 2))
    qry = ref[start : start + m] + rng.normal(0, 8, (min(m, ref.shape[0] - start), 2))
    qry = np.vstack([qry, qry[-1] + rng.uniform(-2000, 2000, (10, 2))])
    radius = float(rng.choice([2.0, 10.0, 25.0, 60.0]))
    gt = from_positions(ref, qry, radius)
    assert gt.n_reference == ref.shape[0] and gt.n_query == qry.shape[0]
    assert [r.tolist() for r in gt.references] == _brute_force(ref, qry, radius)
    np.testing.assert_array_equal(gt.reference_positions, ref)
    np.testing.assert_array_equal(gt.query_positions, qry)
    assert gt.has_positions and gt.n_with_truth < gt.n_query  # the last 10 left the route


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.tuples(st.integers(-60, 60), st.integers(-60, 60)), min_size=1, max_size=40),
    st.lists(st.tuples(st.integers(-60, 60), st.integers(-60, 60)), min_size=1, max_size=40),
    st.sampled_from([1.0, 5.0, 10.0, 25.0, 0.5, 13.0]),
)
def test_from_positions_integer_grid_boundaries(ref, qry, radius):
    # integer coordinates put many pairs exactly at the radius (3-4-5, 5-12-13, 7-24-25...)
    r, q = np.array(ref, dtype=np.float64), np.array(qry, dtype=np.float64)
    gt = from_positions(r, q, radius)
    assert [a.tolist() for a in gt.references] == _brute_force(r, q, radius)


def test_from_positions_radius_is_inclusive():
    ref = np.array([[0.0, 0.0], [25.0, 0.0], [15.0, 20.0], [0.0, -25.0], [25.000001, 0.0], [-17.7, -17.7]])
    ref += [512345.0, 6654321.0]  # UTM-sized coordinates: the differences stay exact
    gt = from_positions(ref, ref[:1], 25.0)
    # 25 exactly (three ways) is within; 25.000001 is not; 17.7 * sqrt 2 = 25.03 is not
    assert gt.references[0].tolist() == [0, 1, 2, 3]
    assert from_positions(ref, ref[:1]) == gt  # 25 m is the default
    assert from_positions(ref, ref[:1], 25.0001).references[0].tolist() == [0, 1, 2, 3, 4]


def test_from_positions_tiny_radius_and_small_chunks(monkeypatch):
    rng = np.random.default_rng(3)
    ref = rng.uniform(-5e6, 5e6, (300, 2))
    qry = np.vstack([ref[::3] + rng.uniform(-1e-3, 1e-3, (100, 2)), rng.uniform(-5e6, 5e6, (50, 2))])
    # more cells per axis than the 2^30 cap: bigger cells, same answer
    gt = from_positions(ref, qry, 1e-3)
    assert [a.tolist() for a in gt.references] == _brute_force(ref, qry, 1e-3)
    dense = _random_route(rng, 200)
    want = from_positions(dense, dense, 30.0)
    monkeypatch.setattr(G.radius, "_CANDIDATES_PER_CHUNK", 5)  # many steps, some of one query
    assert from_positions(dense, dense, 30.0) == want
    assert [a.tolist() for a in want.references] == _brute_force(dense, dense, 30.0)


def test_from_positions_100k_frames():
    # a straight 1 m-spaced route and the query 0.5 m along: query j sees references
    # j - 24 .. j + 25 (|i - j - 0.5| <= 25), clipped to the route
    n = 100_000
    ref = np.column_stack([np.arange(n, dtype=np.float64), np.zeros(n)])
    gt = from_positions(ref, ref + [0.5, 0.0])
    for j in (0, 1, 24, 25, 50_000, n - 26, n - 1):
        assert gt.references[j].tolist() == list(range(max(0, j - 24), min(n, j + 26))), j
    assert sum(r.size for r in gt.references) == 50 * n - sum(range(1, 25)) - sum(range(1, 26))


def test_from_positions_errors():
    good = np.zeros((3, 2))
    with pytest.raises(ValueError, match=r"reference_xy: expected float \[N, 2\]"):
        from_positions(np.zeros((3, 3)), good)
    with pytest.raises(ValueError, match=r"query_xy: expected float \[N, 2\]"):
        from_positions(good, np.zeros((0, 2)))
    with pytest.raises(ValueError, match="query_xy: frame 1 has a non-finite position"):
        from_positions(good, np.array([[0.0, 0.0], [np.nan, 1.0]]))
    for bad in (0, -1, math.inf, "x"):
        with pytest.raises(ValueError, match="radius must be a positive number"):
            from_positions(good, good, bad)
    with pytest.raises(ValueError, match="both reference_positions and query_positions"):
        GroundTruth([[0]], 1, reference_positions=np.zeros((1, 2)))
    with pytest.raises(ValueError, match=r"query_positions: expected float \[1, 2\]"):
        GroundTruth([[0]], 1, reference_positions=np.zeros((1, 2)), query_positions=np.zeros((2, 2)))


def test_distances_from_positions():
    ref = np.array([[0.0, 0.0], [1.0, 0.0], [20.0, 0.0]])
    qry = np.array([[0.0, 3.0], [500.0, 0.0]])
    gt = from_positions(ref, qry, 5.0)
    assert gt.references[0].tolist() == [0, 1] and not gt.has_truth(1)
    assert gt.distance_metres(0, 2) == pytest.approx(math.hypot(20, 3))
    assert gt.distance_metres(1, 0) == math.inf  # no truth
    d = gt.position_distances([0, 0, 0, 1, 5], [0, 1, -1, 2, 0])
    np.testing.assert_allclose(d[:2], [3.0, math.hypot(1, 3)])
    assert math.isnan(d[2]) and d[3] == math.inf and math.isnan(d[4])
    with pytest.raises(ValueError, match="no positions"):
        aligned(3, 2).position_distances([0], [0])
    assert gt != GroundTruth(gt.references, 3, 2)  # same pairs, no positions
    with pytest.raises(ValueError):
        gt.reference_positions[0, 0] = 1.0  # read-only


def test_csv_non_utf8_names_the_line(tmp_path):
    p = tmp_path / "gt.csv"
    p.write_bytes(b"query,reference\n0,0\n1,\xff1\n")
    with pytest.raises(ValueError, match=r"gt\.csv, line 3: expected UTF-8 text"):
        from_csv(p, 3, 3)


# ---------------------------------------------------------------------------------------
# Real data
# ---------------------------------------------------------------------------------------


def test_real_corridor_ground_truth():
    path = DATASETS / "corridor" / "ground_truth.csv"
    if not path.exists():
        pytest.skip(f"real dataset not available: {path}")
    gt = from_csv(path, 111, 111)
    assert gt.n_query == 111 and gt.n_with_truth == 111
    counts = [len(r) for r in gt.references]
    assert min(counts) >= 3 and max(counts) <= 5
    assert sum(counts) == 549
    for q, r in enumerate(gt.references):
        assert r.min() <= q <= r.max()  # the correct references surround the same index
    assert gt.is_correct(0, 0) and gt.is_correct(0, 2) and not gt.is_correct(0, 3)
    with pytest.raises(ValueError, match="transposed|expected"):
        from_matrix(gt.as_matrix()[:, :100], 111, 111)
