"""The streaming Localizer and Map files."""

from __future__ import annotations

import os
import struct
import threading

import numpy as np
import pytest

import seqslam_rs as s
from seqslam_rs import Localizer, Map, Params
from seqslam_rs.evaluate import correct_matches
from seqslam_rs.groundtruth import aligned


def _route(n, seed=0, h=16, w=32):
    return np.random.default_rng(seed).integers(0, 256, (n, h, w), dtype=np.uint8)


def _noisy(frames, seed=1, amp=40):
    rng = np.random.default_rng(seed)
    return np.clip(frames.astype(int) + rng.integers(-amp, amp, frames.shape), 0, 255).astype(np.uint8)


def _indices(matches):
    return np.array([-1 if m is None else m.reference_index for m in matches])


@pytest.mark.parametrize("dtype", ["uint8", "float32"])
def test_localise_equals_batch_trailing(dtype):
    ref = _route(80)
    qry = _noisy(ref[10:70])
    p = Params(template_dtype=dtype, ds=8)
    batch = s.match(ref, qry, params=p)
    out = Localizer(map=Map.from_frames(ref, p)).extend(qry)
    assert all(m is None for m in out[:7]) and all(m is not None for m in out[7:])
    np.testing.assert_array_equal(_indices(out), batch.reference_index)
    np.testing.assert_array_equal([m.score for m in out[7:]], batch.score[7:])
    np.testing.assert_array_equal([m.ratio for m in out[7:]], batch.ratio[7:])
    np.testing.assert_array_equal([m.matched for m in out[7:]], batch.matched[7:])
    assert [m.query for m in out[7:]] == list(range(7, 60))


def test_localise_with_shortened_sequences_equals_batch():
    """ds_min online: the first frames are matched along the frames seen so far, with the
    bits of the offline search (the robust preset without its offline-only q_window)."""
    ref = _route(80)
    qry = _noisy(ref[10:70])
    from seqslam_rs.online import ROBUST_ONLINE

    p = ROBUST_ONLINE.replace(ds=8, ds_min=3)
    batch = s.match(ref, qry, params=p)
    out = Localizer(map=Map.from_frames(ref, p)).extend(qry)
    assert all(m is None for m in out[:2]) and all(m is not None for m in out[2:])
    np.testing.assert_array_equal(_indices(out), batch.reference_index)
    np.testing.assert_array_equal([m.score for m in out[2:]], batch.score[2:])
    np.testing.assert_array_equal([m.ratio for m in out[2:]], batch.ratio[2:])
    assert (_indices(out)[2:] == np.arange(12, 70)).mean() > 0.9


def test_slam_over_reference_then_query_finds_the_reference():
    ref = _route(120, seed=5)
    qry = _noisy(ref[:100], seed=6)
    loc = Localizer(params=Params(ds=10), r_recent=30)
    out = loc.extend(np.concatenate([ref, qry]))
    idx = _indices(out)[120:]
    ok = idx >= 0
    assert (idx[ok][10:] == np.arange(100)[ok][10:]).mean() > 0.95
    assert len(loc.map) == 220


def test_slam_on_nordland_night_then_day(nordland):
    summer, winter = nordland
    out = Localizer(r_recent=50).extend(np.concatenate([summer[:800], winter[:800]]))
    idx = _indices(out)[800:]
    recall = correct_matches(idx, aligned(800, 800), tolerance=2).mean()  # -1 never counts
    assert recall > 0.6, recall


def test_localise_equals_batch_on_nordland(nordland):
    summer, winter = nordland
    batch = s.match(summer, winter[:400])
    out = Localizer(map=Map.from_frames(summer)).extend(winter[:400])
    np.testing.assert_array_equal(_indices(out), batch.reference_index)


def test_velocity_hint_restricts_the_search():
    ref = _route(80)
    loc = Localizer(map=Map.from_frames(ref))
    out = loc.extend(ref[:40], velocity_hints=[0.9] * 40)
    vs = {round(m.velocity, 3) for m in out if m is not None}
    assert vs <= {0.84, 0.88, 0.92, 0.96}, vs
    with pytest.raises(ValueError, match="velocity_hint"):
        loc.step(ref[0], velocity_hint=-1.0)


def test_map_round_trip(tmp_path):
    ref = _route(50)
    m = Map.from_frames(ref, timestamps=np.arange(50) * 0.5, positions=np.ones((50, 2)))
    path = m.save(tmp_path / "night.map")
    for mmap in (True, False):
        back = Map.load(path, mmap=mmap)
        np.testing.assert_array_equal(back.templates, m.templates)
        np.testing.assert_array_equal(back.timestamps, m.timestamps)
        np.testing.assert_array_equal(back.positions, m.positions)
        assert back.params == m.params and back.frame_shape == (16, 32)
    assert not list(tmp_path.glob(".tmp-*"))


def test_broken_map_files_are_clear_errors(tmp_path):
    path = Map.from_frames(_route(30)).save(tmp_path / "a.map")
    data = path.read_bytes()
    cases = {
        "truncated": data[:-100],
        "header-cut": data[:15],
        "corrupted": data[:-10] + bytes([data[-10] ^ 0xFF]) + data[-9:],
        "foreign": b"PK\x03\x04" + data[4:],
        "newer": data[:12] + struct.pack("<I", 99) + data[16:],
        "bad-header": data[:24] + b"{" * 8 + data[32:],
    }
    messages = {"truncated": "truncated", "header-cut": "truncated", "corrupted": "checksum",
                "foreign": "not a seqslam_rs map", "newer": "newer", "bad-header": "corrupted"}
    for name, blob in cases.items():
        p = tmp_path / f"{name}.map"
        p.write_bytes(blob)
        with pytest.raises(ValueError, match=messages[name]):
            Map.load(p)


def test_the_map_is_the_first_argument_and_the_rest_are_keywords():
    ref = _route(40)
    m = Map.from_frames(ref, Params(ds=8))
    qry = _noisy(ref[5:30])
    positional = Localizer(m)
    assert positional.mode == "localise" and positional.params == m.params
    np.testing.assert_array_equal(_indices(positional.extend(qry)),
                                  _indices(Localizer(map=m).extend(qry)))
    with pytest.raises(TypeError, match=r"map: expected a Map, got Params .*params=\.\.\."):
        Localizer(Params(ds=8))
    with pytest.raises(TypeError, match="map: expected a Map"):
        Localizer("x.map")
    with pytest.raises(TypeError, match="positional"):
        Localizer(m, Params(ds=8))


def test_bad_input():
    ref = _route(40)
    m = Map.from_frames(ref)
    loc = Localizer(map=m)
    with pytest.raises(ValueError, match="frame: expected 16x32"):
        loc.step(np.zeros((8, 8), np.uint8))
    with pytest.raises(ValueError, match="frame: expected a grey uint8"):
        loc.step(np.zeros((16, 32), np.float32))
    with pytest.raises(ValueError, match="frame: expected a uint8 template of 512"):
        loc.step(np.zeros(10, np.uint8))
    with pytest.raises(ValueError, match=r"params: the front end \(features=.patch., patch_size=4"):
        Localizer(params=Params(patch_size=4), map=m)
    with pytest.raises(ValueError, match="map: expected a Map"):
        Localizer(mode="localise")
    with pytest.raises(ValueError, match="window"):
        Localizer(params=Params.preset("openseqslam", patch_mode="paper", sad_scale="pixel"), map=m)
    with pytest.raises(ValueError, match="enhance"):
        Localizer(params=Params(enhance="openseqslam"))
    with pytest.raises(ValueError, match="templates"):
        Map(np.zeros((0, 4), np.int16), Params(), (2, 2))


def test_two_localizers_in_two_threads_do_not_interfere():
    refs = [_route(100, seed=i) for i in range(2)]
    qrys = [_noisy(r[20:90], seed=i + 9) for i, r in enumerate(refs)]
    want = [_indices(Localizer(map=Map.from_frames(r)).extend(q)) for r, q in zip(refs, qrys)]
    got: list = [None, None]

    def run(i):
        got[i] = _indices(Localizer(map=Map.from_frames(refs[i])).extend(qrys[i]))

    threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for a, b in zip(want, got):
        np.testing.assert_array_equal(a, b)


def test_map_from_a_loaded_traverse(tmp_path):
    import cv2

    from seqslam_rs import io

    rng = np.random.default_rng(3)
    frames = rng.integers(0, 256, (12, 32, 64), dtype=np.uint8)
    (tmp_path / "f").mkdir()
    for i, f in enumerate(frames):
        cv2.imwrite(str(tmp_path / "f" / f"{i:02d}.png"), f)
    t = io.load_folder(tmp_path / "f", progress=False)
    m = Map.from_frames(t)
    np.testing.assert_array_equal(m.templates, Map.from_frames(frames).templates)


def test_mmap_maps_the_file_that_was_verified(tmp_path, monkeypatch):
    # Issue 23, item 3: the checksum was verified on one descriptor and the path mapped again
    # by name, so a file replaced in between was used unchecked.
    import seqslam_rs.mapfile as mapfile

    a = Map.from_frames(_route(30, seed=1))
    b = Map.from_frames(_route(30, seed=2))
    path = a.save(tmp_path / "m.map")
    b.save(tmp_path / "other.map")
    check = mapfile._check_digest

    def check_then_replace(*args):
        check(*args)
        os.replace(tmp_path / "other.map", path)  # the race: a new file under the same name

    monkeypatch.setattr(mapfile, "_check_digest", check_then_replace)
    got = Map.load(path, mmap=True)
    np.testing.assert_array_equal(np.asarray(got.templates), a.templates)


def test_huge_float_map_templates_are_refused():
    # Issue 23 (smaller): a float32 template of 3e38 was accepted and blanked the next ds
    # matches (its differences overflow).
    t = np.zeros((20, 512), np.float32)
    t[3, 7] = 3e38
    with pytest.raises(ValueError, match="templates: expected finite values of magnitude at most 1e"):
        Map(t, Params(template_dtype="float32"), (16, 32))
