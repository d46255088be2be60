"""Self-checks of the slow oracles (tests/oracle.py) and of the independent
OpenSeqSLAM transcription (tests/openseqslam_numpy.py) on hand-computed cases.

Runs with plain ``pytest tests/test_oracle_selfcheck.py``; imports only numpy,
pytest and the two modules next to this file.
"""

import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402
import openseqslam_numpy as osn  # noqa: E402
import oracle  # noqa: E402
import pytest  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

# --------------------------------------------------------------------------------------
# patch normalisation
# --------------------------------------------------------------------------------------


def _frame_2x8x8():
    """Two 8x8 frames, patch 4. Frame 0 has four hand-analysable 4x4 patches:
    TL: rows 0-1 = 10, rows 2-3 = 20   (mean 15, pop std 5, sample std 5*sqrt(16/15))
    TR: flat 50
    BL: 0..15 row-major               (mean 7.5, pop var 21.25, sample var 340/15)
    BR: all 100 except (4,4) = 116    (mean 101, pop var 15, sample var 16)
    Frame 1 is flat 0."""
    f = np.zeros((2, 8, 8), dtype=np.uint8)
    f[0, 0:2, 0:4] = 10
    f[0, 2:4, 0:4] = 20
    f[0, 0:4, 4:8] = 50
    f[0, 4:8, 0:4] = np.arange(16, dtype=np.uint8).reshape(4, 4)
    f[0, 4:8, 4:8] = 100
    f[0, 4, 4] = 116
    return f


def test_patch_paper_uint8_hand_computed():
    t = oracle.patch_normalise(_frame_2x8x8(), 4, "paper", "uint8")
    assert t.shape == (2, 64) and t.dtype == np.uint8
    img = t[0].reshape(8, 8)
    # TL: z = -1 / +1 -> 16z + 128 = 112 / 144
    assert (img[0:2, 0:4] == 112).all() and (img[2:4, 0:4] == 144).all()
    # TR: flat -> z = 0 -> 128
    assert (img[0:4, 4:8] == 128).all()
    # BL: z(k) = (k - 7.5) / sqrt(21.25); 16 z(0) = -26.03 -> 102, 16 z(7) = -1.736 -> 126,
    #     16 z(8) = 1.736 -> 130, 16 z(15) = 26.03 -> 154
    bl = img[4:8, 0:4].ravel()
    assert bl[0] == 102 and bl[7] == 126 and bl[8] == 130 and bl[15] == 154
    # BR: z = -1/sqrt(15) = -0.258 (16z = -4.13 -> 124),
    #     z = 15/sqrt(15) = 3.873 (16z = 61.97 -> 190)
    br = img[4:8, 4:8]
    assert br[0, 0] == 190 and (br.ravel()[1:] == 124).all()
    # flat frame -> all 128
    assert (t[1] == 128).all()


def test_patch_paper_float32_hand_computed():
    t = oracle.patch_normalise(_frame_2x8x8(), 4, "paper", "float32")
    assert t.dtype == np.float32
    img = t[0].reshape(8, 8)
    np.testing.assert_allclose(img[0:2, 0:4], -1.0)
    np.testing.assert_allclose(img[2:4, 0:4], 1.0)
    np.testing.assert_array_equal(img[0:4, 4:8], 0.0)
    np.testing.assert_allclose(img[4, 4], 15 / math.sqrt(15), rtol=1e-6)
    np.testing.assert_allclose(img[4, 5], -1 / math.sqrt(15), rtol=1e-6)
    np.testing.assert_array_equal(t[1], 0.0)


def test_patch_openseqslam_hand_computed():
    t = oracle.patch_normalise(_frame_2x8x8(), 4, "openseqslam", "uint8")
    img = t[0].reshape(8, 8)
    # TL: sample std 5.164, z = -/+0.968 -> 126 / 128
    assert (img[0:2, 0:4] == 126).all() and (img[2:4, 0:4] == 128).all()
    # TR: flat -> NaN -> 0
    assert (img[0:4, 4:8] == 0).all()
    # BL: sample std 4.761; z(0) = -1.575 -> 125.42 -> 125; z(15) -> 128.58 -> 129
    bl = img[4:8, 0:4].ravel()
    assert bl[0] == 125 and bl[15] == 129 and bl[7] == 127 and bl[8] == 127
    # BR: sample std 4; z = -0.25 -> 126.75 -> 127, z = 3.75 -> 130.75 -> 131
    br = img[4:8, 4:8]
    assert br[0, 0] == 131 and (br.ravel()[1:] == 127).all()
    assert (t[1] == 0).all()
    # the MATLAB transcription agrees on this frame
    np.testing.assert_array_equal(osn.patch_normalize(_frame_2x8x8(), 4).reshape(2, 64), t)


def test_patch_remainder_strips():
    f = np.arange(25, dtype=np.uint8).reshape(1, 5, 5)
    p = oracle.patch_normalise(f, 4, "paper", "uint8").reshape(5, 5)
    # right strip (4x1) 4, 9, 14, 19 and bottom strip (1x4) 20..23: z = -+1.342, -+0.447
    assert list(p[0:4, 4]) == [107, 121, 135, 149]
    assert list(p[4, 0:4]) == [107, 121, 135, 149]
    assert p[4, 4] == 128  # single pixel: std 0 -> z 0
    # 4x4 block: mean 9, pop var 32.5; 16 z(0,0) = -25.26 -> 103; 16 z(3,3) -> 153
    assert p[0, 0] == 103 and p[3, 3] == 153
    o = oracle.patch_normalise(f, 4, "openseqslam", "uint8").reshape(5, 5)
    assert list(o[0:4, 4]) == [4, 9, 14, 19] and list(o[4]) == [20, 21, 22, 23, 24]
    # sample var 34.667: z(0,0) = -1.529 -> 125.47 -> 125; z(3,3) -> 129
    assert o[0, 0] == 125 and o[3, 3] == 129
    np.testing.assert_array_equal(osn.patch_normalize(f, 4).reshape(5, 5), o)


def test_patch_openseqslam_float_remainder_rounding():
    f = np.zeros((1, 3, 3), dtype=np.float64)
    f[0, 2, :] = [2.5, -1.0, 300.0]
    f[0, :2, 2] = [0.5, 1.49]
    o = oracle.patch_normalise(f, 2, "openseqslam", "uint8").reshape(3, 3)
    assert list(o[2]) == [3, 0, 255]  # half away from zero, clamped
    assert list(o[:2, 2]) == [1, 1]
    assert (o[:2, :2] == 0).all()  # flat complete patch -> 0


def test_round_order_is_openseqslams():
    """OpenSeqSLAM (prior-art 1.3) writes ``127 + round(z)``; it differs from
    ``round(127 + z)`` when z is exactly -k.5, e.g. the 2x2 patch [[0, 0], [0, 4]]:
    mean 1, sample std 2, z = -0.5 / 1.5."""
    f = np.array([[[0, 0], [0, 4]]], dtype=np.uint8)
    assert list(oracle.patch_normalise(f, 2, "openseqslam", "uint8")[0]) == [126, 126, 126, 129]
    assert list(osn.patch_normalize(f, 2).ravel()) == [126, 126, 126, 129]


# --------------------------------------------------------------------------------------
# difference matrix
# --------------------------------------------------------------------------------------


def test_difference_matrix_3x3():
    ref = np.array([[0, 0], [1, 2], [3, 3]], dtype=np.uint8)
    qry = np.array([[1, 1], [0, 2], [4, 0]], dtype=np.uint8)
    D = oracle.difference_matrix(ref, qry, 2)
    assert D.dtype == np.float64 and D.shape == (3, 3)
    np.testing.assert_array_equal(D, [[1.0, 1.0, 2.0], [0.5, 0.5, 2.5], [2.0, 2.0, 2.0]])
    # the MATLAB transcription (columns = images, divided by n = 3 references)
    Dm = osn.difference_matrix(ref.T.astype(np.float32), qry.T.astype(np.float32))
    np.testing.assert_allclose(Dm, D * 2 / 3, rtol=1e-6)


# --------------------------------------------------------------------------------------
# velocities and offsets
# --------------------------------------------------------------------------------------


def test_velocities_examples():
    v = oracle.velocities("openseqslam", 10, 0.8, 1.2, 0.1, 1.0)
    np.testing.assert_allclose(v, [0.8, 0.9, 1.0, 1.1, 1.2], rtol=0, atol=1e-12)
    v = oracle.velocities("trailing", 10, 0.84, 1.19, 0.04, 1.0)
    assert len(v) == 9
    np.testing.assert_allclose(v, 0.84 + 0.04 * np.arange(9), atol=1e-12)
    assert oracle.velocities("centred", 10, 0.84, 1.19, 0.04, 1.0) == v
    # v_av scales the grid
    v = oracle.velocities("trailing", 10, 0.8, 1.2, 0.2, 2.0)
    np.testing.assert_allclose(v, [1.6, 2.0, 2.4])
    # odd ds is forced even in openseqslam: ds = 9 -> 10
    v = oracle.velocities("openseqslam", 9, 0.8, 1.2, 0.1, 1.0)
    np.testing.assert_allclose(v, [0.8, 0.9, 1.0, 1.1, 1.2])
    # non-integer vmin * ds: 16 * 0.8 = 12.8, 13.8, ..., 18.8 (<= 19.2)
    v = oracle.velocities("openseqslam", 16, 0.8, 1.2, 0.1, 1.0)
    np.testing.assert_allclose(v, (12.8 + np.arange(7)) / 16)


def test_offsets_examples():
    t, o = oracle.trajectory_offsets("openseqslam", 10, 0.8)
    assert t == list(range(-5, 6))
    assert o == [0, 0, 1, 2, 3, 4, 4, 5, 6, 7, 8]
    o = oracle.trajectory_offsets("openseqslam", 10, 1.2)[1]
    assert o == [0, 1, 2, 3, 4, 6, 7, 8, 9, 10, 12]
    assert oracle.trajectory_offsets("openseqslam", 10, 1.0)[1] == list(range(11))
    t, o = oracle.trajectory_offsets("trailing", 5, 1.0)
    assert t == [-4, -3, -2, -1, 0] and o == [-4, -3, -2, -1, 0]
    # round half away: 1.5 * 3 = 4.5 -> 5, 1.5 * 1 = 1.5 -> 2
    assert oracle.trajectory_offsets("trailing", 4, 1.5) == ([-3, -2, -1, 0], [-5, -3, -2, 0])
    t, o = oracle.trajectory_offsets("centred", 4, 1.5)
    assert t == [-1, 0, 1, 2] and o == [-2, 0, 2, 3]
    assert oracle.trajectory_offsets("centred", 5, 1.0) == ([-2, -1, 0, 1, 2], [-2, -1, 0, 1, 2])
    assert len(oracle.trajectory_offsets("centred", 10, 1.0)[0]) == 10


# --------------------------------------------------------------------------------------
# neighbourhood normalisation
# --------------------------------------------------------------------------------------


def test_normalise_neighbourhood_hand_computed():
    D = np.array([[1.0], [2.0], [3.0], [4.0]])
    # r_window 2 -> h 1: windows [1,2], [1,2,3], [2,3,4], [3,4]
    p = oracle.normalise_neighbourhood(D, 2, "paper", eps=0.0)
    np.testing.assert_allclose(p[:, 0], [-1.0, 0.0, 0.0, 1.0])
    o = oracle.normalise_neighbourhood(D, 2, "openseqslam")
    # sample std: [1,2] -> 0.7071, z(1) = -0.7071; [1,2,3] -> 1, z = 0; shift by min -0.7071
    np.testing.assert_allclose(o[:, 0], np.array([-1, 0, 0, 1]) / math.sqrt(2) + 1 / math.sqrt(2))
    # a constant window -> +inf (openseqslam), 0 (paper); finite cells shifted
    D = np.array([[5.0, 1.0], [5.0, 2.0], [5.0, 3.0]])
    o = oracle.normalise_neighbourhood(D, 2, "openseqslam")
    assert np.isinf(o[:, 0]).all() and np.isfinite(o[:, 1]).all() and o[:, 1].min() == 0.0
    p = oracle.normalise_neighbourhood(D, 2, "paper")
    assert (p[:, 0] == 0.0).all()
    # MATLAB transcription: exact-integer flat window -> NaN (== oracle's +inf), same finite cells
    m = osn.contrast_enhancement(D.astype(np.float32), 2)
    assert np.isnan(m[:, 0]).all()
    np.testing.assert_allclose(m[:, 1], o[:, 1], atol=1e-6)


# --------------------------------------------------------------------------------------
# search
# --------------------------------------------------------------------------------------


def _diag_dd(n):
    DD = np.ones((n, n))
    np.fill_diagonal(DD, 0.0)
    return DD


def test_search_trailing_diagonal():
    DD = _diag_dd(20)
    vs = oracle.velocities("trailing", 5, 0.8, 1.2, 0.1, 1.0)
    r = oracle.search(DD, "trailing", 5, vs, 10, "mean")
    assert list(r["reference_index"]) == [-1] * 4 + list(range(4, 20))
    assert np.isnan(r["ratio"][:4]).all() and np.isnan(r["velocity"][:4]).all()
    # ds = 5: v = 0.9 already rounds to the identity offsets (-round(3.6) = -4, ...),
    # and the first velocity wins ties
    assert oracle.trajectory_offsets("trailing", 5, 0.9)[1] == [-4, -3, -2, -1, 0]
    np.testing.assert_array_equal(r["velocity"][4:], np.float32(0.9))
    np.testing.assert_array_equal(r["score"][4:], 0.0)
    s = math.sqrt(10)  # floor = -sqrt(2 * 5); second best = 1.0 (no diagonal cell)
    np.testing.assert_allclose(r["ratio"][4:], s / (1 + s), rtol=1e-6)
    for k in ("reference_index", "velocity", "score", "ratio"):
        assert r[k].shape == (20,)
    assert r["reference_index"].dtype == np.int64 and r["ratio"].dtype == np.float32


def test_search_centred_diagonal():
    DD = _diag_dd(20)
    vs = oracle.velocities("centred", 5, 0.8, 1.2, 0.1, 1.0)
    r = oracle.search(DD, "centred", 5, vs, 10, "mean")
    assert list(r["reference_index"]) == [-1, -1] + list(range(2, 18)) + [-1, -1]
    # ds = 5 centred: even v = 0.8 rounds to the identity (round(1.6) = 2) -> first v
    np.testing.assert_array_equal(r["velocity"][2:18], np.float32(0.8))
    # ds = 10: t = -4..5; v = 0.9 still gives the identity (round(4.5) = 5, half away)
    DD = _diag_dd(30)
    r = oracle.search(DD, "centred", 10, vs, 10, "mean")
    assert list(r["reference_index"]) == [-1] * 4 + list(range(4, 25)) + [-1] * 5
    np.testing.assert_array_equal(r["velocity"][4:25], np.float32(0.9))
    r = oracle.search(DD, "trailing", 10, vs, 10, "mean")
    assert list(r["reference_index"]) == [-1] * 9 + list(range(9, 30))
    np.testing.assert_array_equal(r["velocity"][9:], np.float32(1.0))


def test_search_openseqslam_diagonal():
    DD = _diag_dd(30)
    vs = oracle.velocities("openseqslam", 10, 0.8, 1.2, 0.1, 1.0)
    r = oracle.search(DD, "openseqslam", 10, vs, 10, "sum")
    assert list(r["reference_index"]) == [-1] * 5 + list(range(5, 25)) + [-1] * 5
    np.testing.assert_array_equal(r["score"][5:25], 0.0)
    np.testing.assert_array_equal(r["ratio"][5:25], 0.0)  # 0 / second
    # the MATLAB transcription finds the same
    m = osn.find_matches(DD.astype(np.float32), 10, 0.8, 1.2, 10)
    assert list(np.nan_to_num(m[:, 0] - 1, nan=-1).astype(int)) == list(r["reference_index"])


def test_search_ties_and_no_valid_trajectory():
    # all zeros: every valid trajectory scores 0 -> first valid anchor, first velocity
    vs = oracle.velocities("trailing", 5, 0.8, 1.2, 0.1, 1.0)
    r = oracle.search(np.zeros((20, 20)), "trailing", 5, vs, 10, "mean")
    # trailing, v = 0.8: o_0 = -round(3.2) = -3 -> first valid anchor is 3
    assert r["reference_index"][10] == 3 and r["velocity"][10] == np.float32(0.8)
    np.testing.assert_allclose(r["ratio"][10], 1.0)  # second best (anchor 9) also 0
    # openseqslam with too few references: no valid trajectory at all
    r = oracle.search(np.zeros((5, 20)), "openseqslam", 10, [0.8, 1.0], 10, "sum")
    assert (r["reference_index"] == -1).all() and np.isnan(r["score"]).all()
    # no anchor outside the exclusion window -> second = inf -> ratio 0
    r = oracle.search(_diag_dd(8), "trailing", 3, [1.0], 10, "mean")
    assert list(r["reference_index"][2:]) == list(range(2, 8))
    np.testing.assert_array_equal(r["ratio"][2:], 0.0)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(12, 22),
    m=st.integers(11, 16),
    seed=st.integers(0, 2**32 - 1),
    levels=st.integers(2, 40),
)
def test_search_openseqslam_matches_transcription_on_exact_grid(n, m, seed, levels):
    """DD values on a grid of multiples of 1/8 (sums exact in float32 and float64),
    with ties and a few NaN cells: index and ratio must agree exactly, including
    MATLAB's first-minimum tie rule."""
    rng = np.random.default_rng(seed)
    DD = rng.integers(0, levels, (n, m)).astype(np.float64) / 8.0
    DD[rng.random((n, m)) < 0.03] = np.nan
    vs = oracle.velocities("openseqslam", 10, 0.8, 1.2, 0.1, 1.0)
    r = oracle.search(DD, "openseqslam", 10, vs, 10, "sum")
    mat = osn.find_matches(DD.astype(np.float32), 10, 0.8, 1.2, 10)
    ok = r["reference_index"] >= 0
    assert ok.any()
    assert np.array_equal(mat[ok, 0] - 1, r["reference_index"][ok])
    np.testing.assert_array_equal(r["score"][ok] >= 0, True)
    finite = ok & np.isfinite(mat[:, 1])
    np.testing.assert_allclose(mat[finite, 1], r["ratio"][finite], rtol=1e-6)


# --------------------------------------------------------------------------------------
# end to end: oracle (openseqslam mode) vs the MATLAB transcription
# --------------------------------------------------------------------------------------


def _oracle_openseqslam(ref, qry, ds=10):
    rt = oracle.patch_normalise(ref, 8, "openseqslam", "uint8")
    qt = oracle.patch_normalise(qry, 8, "openseqslam", "uint8")
    D = oracle.difference_matrix(rt, qt, ref.shape[0])
    DD = oracle.normalise_neighbourhood(D, 10, "openseqslam")
    vs = oracle.velocities("openseqslam", ds, 0.8, 1.2, 0.1, 1.0)
    return D, DD, oracle.search(DD, "openseqslam", ds, vs, 10, "sum")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_oracle_matches_openseqslam_transcription(seed):
    rng = np.random.default_rng(seed)
    ref = rng.integers(0, 256, (40, 16, 16), dtype=np.uint8)
    qry = rng.integers(0, 256, (40, 16, 16), dtype=np.uint8)
    # make the traverses related so there is a real match structure
    noisy = ref[3:33].astype(int) + rng.integers(-40, 41, (30, 16, 16))
    qry[5:35] = np.clip(noisy, 0, 255).astype(np.uint8)
    D, DD, r = _oracle_openseqslam(ref, qry)
    m = osn.openseqslam(ref, qry)
    np.testing.assert_allclose(m["D"], D, rtol=1e-6)
    assert np.array_equal(np.isnan(m["DD"]), np.isinf(DD))
    np.testing.assert_allclose(m["DD"], DD, atol=2e-5)
    idx_o, idx_m = r["reference_index"], m["reference_index"]
    assert np.array_equal(idx_o < 0, idx_m < 0)
    assert (idx_o >= 0).sum() == 30
    vs = oracle.velocities("openseqslam", 10, 0.8, 1.2, 0.1, 1.0)
    for j in np.flatnonzero(idx_o != idx_m):
        # only a float near-tie may resolve differently: compare the oracle's best scores
        best, _, _ = oracle.anchor_scores(DD, "openseqslam", 10, vs, j, "sum")
        assert best[idx_m[j] - 5] == pytest.approx(best[idx_o[j] - 5], rel=1e-5)
    same = (idx_o == idx_m) & (idx_o >= 0)
    assert same.sum() >= 28
    np.testing.assert_allclose(m["ratio"][same], r["ratio"][same], rtol=1e-4)
    # the related stretch is found: query j ~ reference j - 2
    good = np.abs(idx_m[8:32] - (np.arange(8, 32) - 2)) <= 1
    assert good.mean() > 0.8
