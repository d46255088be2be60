"""Tests for seqslam_rs.groundtruth: the GroundTruth representation and its loaders."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from seqslam_rs.groundtruth import (
    GroundTruth,
    aligned,
    from_correspondences,
    from_csv,
    from_lists,
    from_matrix,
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
    gt = aligned(10, 12, 2)
    assert refs(gt, 0) == [0, 1, 2]
    assert refs(gt, 5) == [3, 4, 5, 6, 7]
    assert refs(gt, 10) == [8, 9]  # clipped band
    assert refs(gt, 11) == [9]
    assert aligned(10, 13, 2).has_truth(11) and not aligned(10, 13, 2).has_truth(12)
    assert refs(aligned(5, 5, 0), 3) == [3]
    half = aligned(10, 20, 0, velocity=0.5)  # reference advances 0.5 per query frame
    assert [int(half.references[q][0]) for q in range(6)] == [0, 1, 1, 2, 2, 3]  # half up
    off = aligned(10, 5, 1, offset=3)
    assert refs(off, 0) == [2, 3, 4]
    with pytest.raises(ValueError, match="tolerance"):
        aligned(5, 5, -1)
    with pytest.raises(ValueError, match="velocity"):
        aligned(5, 5, 1, velocity=0)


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
    wide = from_correspondences([[0, 0], [4, 4]], 10, 5, tolerance=1)
    assert refs(wide, 0) == [0, 1] and refs(wide, 2) == [1, 2, 3]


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
    with pytest.raises(ValueError, match="tolerance"):
        from_csv(f, 10, 4, one_based=True, tolerance=1)


def test_csv_oss2_zero_based_hint(tmp_path):
    f = _write(tmp_path / "gt.csv", "0,0,1\n")
    with pytest.raises(ValueError, match=r"gt\.csv, line 1.*0-based"):
        from_csv(f, 5, 5, one_based=True)


def test_csv_pair_list_with_header(tmp_path):
    f = _write(tmp_path / "pairs.csv", "query,reference\n0,0\n0,1\n2,3\n")
    gt = from_csv(f, 5, 3)
    assert refs(gt, 0) == [0, 1] and not gt.has_truth(1) and refs(gt, 2) == [3]
    gt2 = from_csv(f, 5, 3, tolerance=1)
    assert refs(gt2, 0) == [0, 1, 2] and refs(gt2, 2) == [2, 3, 4]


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
    gt_tol = from_lists([[2]], 5, tolerance=1)
    assert refs(gt_tol, 0) == [1, 2, 3]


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
@given(st.integers(2, 40), st.integers(2, 40), st.integers(0, 3))
def test_csv_pairs_round_trip(tmp_path_factory, n_ref, n_q, tol):
    gt = aligned(n_ref, n_q, tol)
    f = tmp_path_factory.mktemp("rt") / "pairs.csv"
    lines = ["query,reference"] + [f"{q},{r}" for q, r in gt.pairs().tolist()]
    f.write_text("\n".join(lines) + "\n")
    assert from_csv(f, n_ref, n_q) == gt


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
