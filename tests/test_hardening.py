"""Hostile input: every reproducer of a crash, hang or silent wrong number becomes a clear
exception. Reproducers that could kill the interpreter run in a subprocess, which must end
with a Python exception (exit code 1 and the expected message), never a signal."""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import cv2
import numpy as np
import oracle
import pytest

import seqslam_rs
from seqslam_rs import Localizer, Map, MatchResult, Params, _core, match, match_matrix
from seqslam_rs.cli import main

#: Prepended to every child's code: ``sigint_after(s)`` sends the child SIGINT ``s`` seconds
#: later from a thread and records when in ``sent`` (the latest is ``sent[-1]``).
_SIGINT_AFTER = """
import os, signal, threading, time
sent = []
def sigint_after(delay):
    def fire():
        time.sleep(delay)
        sent.append(time.perf_counter())
        os.kill(os.getpid(), signal.SIGINT)
    threading.Thread(target=fire, daemon=True).start()
"""


def _child(code: str, timeout: float = 120) -> subprocess.CompletedProcess:
    # SIGINT at its default in the child, so that Python installs its KeyboardInterrupt
    # handler even when the tests run in the background (a shell ignores SIGINT there, and
    # an ignored SIGINT is inherited: the Ctrl-C tests would see no interruption).
    return subprocess.run([sys.executable, "-c", _SIGINT_AFTER + textwrap.dedent(code)],
                          capture_output=True, text=True, timeout=timeout,
                          preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _ends_with(proc: subprocess.CompletedProcess, exc: str, text: str = "") -> None:
    assert proc.returncode == 1, (proc.returncode, proc.stderr[-2000:])  # not -SIGABRT/-SIGBUS
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith(exc) and text in last, last


# --- crashes and hangs ------------------------------------------------------------------

def test_truncating_a_loaded_map_does_not_kill_the_localizer(tmp_path):
    proc = _child(f"""
        import os, numpy as np
        from seqslam_rs import Map, Localizer, Params
        rng = np.random.default_rng(0)
        fr = rng.integers(0, 256, (40, 32, 64), dtype=np.uint8)
        p = Map.from_frames(fr, Params(ds=5)).save({str(tmp_path / 'r.map')!r})
        loc = Localizer(map=Map.load(p))
        first = [loc.step(f) for f in fr[:15]]
        os.truncate(p, 0)
        rest = [loc.step(f) for f in fr[15:]]
        assert rest[-1].reference_index == 39, rest[-1]
        print("ok")
    """)
    assert proc.returncode == 0 and "ok" in proc.stdout, proc.stderr[-2000:]


def test_trajectory_memory_bomb_is_refused_quickly():
    with pytest.raises(ValueError, match="trajectory cells"):
        Params(ds=100000, vmin=0.01, vmax=100.0, vstep=0.01)
    with pytest.raises(ValueError, match="ds: expected an integer <= 100000"):
        Params(ds=2**64)


def test_rust_allocation_failure_is_a_memory_error():
    proc = _child("""
        import numpy as np
        from seqslam_rs import match
        R = np.broadcast_to(np.zeros((1, 1, 1), np.uint8), (10**6, 1000, 1000))
        match(R, R)
    """)
    _ends_with(proc, "seqslam_rs.errors.OutOfMemory", "frames")  # a MemoryError


def test_kept_matrices_beyond_memory_are_a_memory_error():
    M = np.broadcast_to(np.zeros((1, 1), np.float32), (10**6, 10**6))
    with pytest.raises(MemoryError, match="keep_matrices"):
        match_matrix(M, keep_matrices=True)


def test_map_load_on_a_fifo_returns(tmp_path):
    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs on this platform")
    os.mkfifo(tmp_path / "f.map")
    proc = _child(f"""
        from seqslam_rs import Map
        Map.load({str(tmp_path / 'f.map')!r})
    """, timeout=30)
    _ends_with(proc, "ValueError", "regular file")


@pytest.mark.parametrize("preset", ["paper", "robust"])
def test_sigint_during_a_long_match_stops_within_half_a_second(preset):
    # The child measures the time from its own SIGINT to the KeyboardInterrupt (robust: the
    # normalisation across queries of a block runs in steps too).
    proc = _child(f"""
        import numpy as np
        from seqslam_rs import match
        rng = np.random.default_rng(0)
        R = rng.integers(0, 256, (16000, 32, 64), dtype=np.uint8)
        sigint_after(0.5)
        try:
            match(R, R, {preset!r}, progress=False)
            print("finished before the signal")
        except KeyboardInterrupt:
            print(f"latency {{time.perf_counter() - sent[0]:.3f}}")
    """)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = proc.stdout.strip()
    assert out.startswith("latency"), out
    assert float(out.split()[1]) < 0.5, out


# --- extreme finite values ---------------------------------------------------------------

def test_scaled_matrices_match_like_the_original():
    rng = np.random.default_rng(1)
    M = rng.random((80, 60), dtype=np.float32)
    base = match_matrix(M, ds=5)
    for k in (1e3, 1e20, 1e30, 1e36):
        r = match_matrix(M * np.float32(k), ds=5)
        np.testing.assert_array_equal(r.reference_index, base.reference_index)
        np.testing.assert_allclose(r.score, base.score, rtol=1e-5)
    with pytest.raises(ValueError, match="magnitude"):
        match_matrix(M * np.float32(1e20), preset="openseqslam", ds=4)


@pytest.mark.parametrize("simd", _core.simd_levels())
def test_normalisation_of_float32_extremes_is_finite(simd):
    X = np.full((40, 70), 3e38, np.float32)
    X[::2] = -3e38
    out = _core.normalise_neighbourhood(X, 10, "paper", 1e-6, simd, 1)
    assert np.isfinite(out).all()
    np.testing.assert_allclose(out, oracle.normalise_neighbourhood(X, 10, "paper"), rtol=1e-5)


def test_patch_normalisation_is_scale_free_for_float_frames():
    rng = np.random.default_rng(2)
    fr = rng.random((3, 16, 24))
    want = _core.patch_normalise(fr, 8, "paper", "float32", 1)
    for k in (1e155, 1e300, 1e-300, 1e-160, 1e-310):  # 1e-310: subnormal pixels
        got = _core.patch_normalise(fr * k, 8, "paper", "float32", 1)
        np.testing.assert_allclose(got, want, atol=1e-5)


def test_difference_matrix_refuses_non_finite_templates():
    T = np.random.default_rng(3).random((5, 16), dtype=np.float32)
    T[2, 3] = np.inf
    with pytest.raises(ValueError, match=r"finite.*\[2, 3\]"):
        _core.difference_matrix(T, T, Params(template_dtype="float32").compiled, "auto", 1)


# --- API strictness -------------------------------------------------------------------------

def test_numpy_scalars_are_accepted():
    rng = np.random.default_rng(4)
    R = rng.integers(0, 256, (40, 16, 32), dtype=np.uint8)
    a = match(R, R, ds=np.int64(6), vmin=np.float32(0.8), r_window=np.uint16(8))
    b = match(R, R, ds=6, vmin=float(np.float32(0.8)), r_window=8)
    assert a == b and type(a.params.ds) is int


@pytest.mark.parametrize("kw", [{"ds": 2**64}, {"r_exclude": 2**64}, {"patch_size": 2**70},
                                {"vmax": 10**400}, {"n_threads": 2**64}])
def test_huge_integers_are_value_errors(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        Params(**kw)


def test_localizer_arguments_and_threads(tmp_path):
    rng = np.random.default_rng(5)
    fr = rng.integers(0, 256, (30, 32, 64), dtype=np.uint8)
    m = Map.from_frames(fr, Params(ds=4))
    with pytest.raises(ValueError, match="r_recent"):
        Localizer(r_recent=2**64)
    with pytest.raises(ValueError, match="r_recent"):
        Localizer(r_recent=-1)
    loc = Localizer(map=m)
    loc._busy.acquire()  # as if another thread were inside step()
    try:
        with pytest.raises(RuntimeError, match="one Localizer per thread"):
            loc.step(fr[0])
    finally:
        loc._busy.release()
    # Real threads: every call either works or says what to do; nothing else escapes.
    errors: list[BaseException] = []

    def run():
        for f in fr:
            try:
                loc.step(f)
            except RuntimeError as e:
                assert "one Localizer per thread" in str(e)
            except BaseException as e:  # noqa: BLE001
                errors.append(e)

    ts = [threading.Thread(target=run) for _ in range(3)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert not errors


def test_crafted_result_files_are_value_errors(tmp_path):
    rng = np.random.default_rng(6)
    R = rng.integers(0, 256, (30, 16, 32), dtype=np.uint8)
    good = match(R, R, ds=5).save(tmp_path / "r.npz")
    assert MatchResult.load(good) is not None
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}
    cases = [
        {**arrays, "meta": np.array("[1, 2]")},
        {**arrays, "meta": np.array('{"format": "seqslam_rs.MatchResult"}')},
        {**arrays, "score": np.zeros((2, 2))},
        {**arrays, "matched": np.zeros(30, np.float32)},
        {k: v for k, v in arrays.items() if k != "ratio"},
        {**arrays, "difference": np.zeros((3, 3), np.float32)},
        {**arrays, "bogus": np.zeros(1)},
    ]
    p = tmp_path / "bad.npz"
    for c in cases:
        np.savez(p, **c)
        with pytest.raises(ValueError, match="bad.npz"):
            MatchResult.load(p)
    for data in (b"", b"PK\x03\x04garbage", b"\x93NUMPY" + b"\0" * 20):
        p.write_bytes(data)
        with pytest.raises(ValueError, match="bad.npz"):
            MatchResult.load(p)


def test_images_above_max_pixels_are_refused_from_the_header(tmp_path):
    from seqslam_rs import io

    # A PNG signature and an IHDR chunk claiming 100000 x 100000 pixels, nothing else.
    ihdr = struct.pack(">II5B", 100_000, 100_000, 8, 2, 0, 0, 0)
    bomb = b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + b"IHDR" + ihdr + b"\0" * 4
    (tmp_path / "imgs").mkdir()
    (tmp_path / "imgs" / "a.png").write_bytes(bomb)
    cv2.imwrite(str(tmp_path / "imgs" / "b.png"), np.zeros((32, 64), np.uint8))
    with pytest.raises(ValueError, match=r"a\.png is 100000x100000.*max_pixels"):
        io.read_image(tmp_path / "imgs" / "a.png")
    with pytest.raises(ValueError, match="max_pixels"):
        io.load_folder(tmp_path / "imgs", progress=False)
    with pytest.warns(UserWarning):
        t = io.load_folder(tmp_path / "imgs", progress=False, skip_bad=True)
    assert t.names == ["b.png"]
    with pytest.raises(ValueError, match="max_pixels"):
        io.load_folder(tmp_path / "imgs", progress=False, max_pixels=0)


def test_image_size_parser_never_raises():
    from seqslam_rs.imagesize import image_size

    img = np.random.default_rng(7).integers(0, 256, (30, 40, 3), dtype=np.uint8)
    rng = np.random.default_rng(8)
    for ext in (".png", ".jpg", ".bmp", ".tif"):
        data = cv2.imencode(ext, img)[1].tobytes()
        assert image_size(data) == (40, 30), ext
        for k in range(0, min(len(data), 400)):
            assert image_size(data[:k]) in (None, (40, 30))
        for _ in range(500):
            bad = bytearray(data)
            for i in rng.integers(0, min(len(bad), 300), 3):
                bad[i] = int(rng.integers(0, 256))
            r = image_size(bytes(bad))
            assert r is None or (len(r) == 2 and all(isinstance(v, int) for v in r))


# --- command line -----------------------------------------------------------------------------

@pytest.fixture()
def small_map(tmp_path):
    rng = np.random.default_rng(9)
    folder = tmp_path / "ref"
    folder.mkdir()
    for i, f in enumerate(rng.integers(0, 256, (20, 32, 64), dtype=np.uint8)):
        cv2.imwrite(str(folder / f"{i:03d}.png"), f)
    assert main(["learn", str(folder), "--out", str(tmp_path / "r.map"), "-q"]) == 0
    return tmp_path


@pytest.mark.parametrize("setting", ["window=centred", "patch_size=4", "enhance=openseqslam",
                                     "ds=18446744073709551616"])
def test_localise_bad_settings_are_usage_errors(small_map, setting, capsys):
    t = small_map
    code = main(["localise", "--map", str(t / "r.map"), str(t / "ref"), "--out", str(t / "o"),
                 "--set", setting, "-q"])
    assert code == 2, capsys.readouterr().err
    assert not (t / "o").exists()


def test_learn_refuses_parameters_localise_cannot_use(small_map, capsys):
    t = small_map
    code = main(["learn", str(t / "ref"), "--out", str(t / "c.map"), "--set", "window=centred", "-q"])
    assert code == 2 and "window" in capsys.readouterr().err
    assert not (t / "c.map").exists()


def test_outputs_under_a_file_are_refused_before_work(small_map, capsys):
    t = small_map
    (t / "afile").write_text("x")
    assert main(["match", str(t / "ref"), str(t / "ref"), "--out", str(t / "afile" / "sub"),
                 "-q"]) == 2
    assert "is not a folder" in capsys.readouterr().err
    assert main(["learn", str(t / "ref"), "--out", str(t / "afile" / "m.map"), "-q"]) == 2
    assert main(["localise", "--map", str(t / "r.map"), str(t / "ref"), "--out",
                 str(t / "afile" / "o"), "-q"]) == 2


def test_bad_map_files_are_usage_errors(small_map, capsys):
    t = small_map
    (t / "d.map").mkdir()
    (t / "z.map").write_bytes(b"")
    for m in ("d.map", "z.map", "missing.map"):
        assert main(["localise", "--map", str(t / m), str(t / "ref"), "--out", str(t / "o"),
                     "-q"]) == 2
        assert m in capsys.readouterr().err


def test_non_utf8_config_and_ground_truth_name_the_file(small_map, capsys):
    t = small_map
    (t / "bad.toml").write_bytes(b"ds = 5\n\xff\xfe\n")
    assert main(["match", str(t / "ref"), str(t / "ref"), "--out", str(t / "o"), "--config",
                 str(t / "bad.toml"), "-q"]) == 2
    assert "bad.toml" in capsys.readouterr().err
    (t / "gt.csv").write_bytes(b"reference,query\n0,0\n\xff\n")
    code = main(["match", str(t / "ref"), str(t / "ref"), "--out", str(t / "o2"), "--gt",
                 str(t / "gt.csv"), "-q"])
    assert code == 2 and "gt.csv" in capsys.readouterr().err


def test_bomb_config_is_a_usage_error(small_map, capsys):
    t = small_map
    (t / "bomb.toml").write_text("ds = 100000\nvmin = 0.01\nvmax = 100.0\nvstep = 0.01\n")
    assert main(["match", str(t / "ref"), str(t / "ref"), "--out", str(t / "o"), "--config",
                 str(t / "bomb.toml"), "-q"]) == 2
    assert "trajectory cells" in capsys.readouterr().err


def test_interrupt_after_the_output_is_complete_says_so(tmp_path, capsys):
    from seqslam_rs import cli

    def command() -> int:
        cli.common._mark_completed(tmp_path / "out")
        raise KeyboardInterrupt

    assert cli.common.run_command(command, debug=False) == 130
    assert "written in full" in capsys.readouterr().err
    assert cli.common.run_command(lambda: (_ for _ in ()).throw(KeyboardInterrupt), debug=False) == 130
    assert "no output was written" in capsys.readouterr().err


def test_version_is_exposed():
    assert seqslam_rs.__version__


# --- second round (an adversarial review of the first) ----------------------------------------

def test_sigint_stops_every_long_stage_call_within_half_a_second():
    proc = _child("""
        import numpy as np
        import seqslam_rs as s
        from seqslam_rs import _core
        rng = np.random.default_rng(0)
        M = rng.random((3000, 3000), dtype=np.float32)
        # About 3 s of patch normalisation on one thread: well past the signal at 1 s.
        F = rng.integers(0, 256, (16000, 256, 256), dtype=np.uint8)
        long_search = s.Params(ds=200).compiled
        calls = {
            "normalise_neighbourhood": lambda: _core.normalise_neighbourhood(
                M, 999, "paper", 1e-6, "auto", 2),
            "search": lambda: _core.search(M, long_search, "auto", 2),
            "patch_normalise": lambda: _core.patch_normalise(F, 8, "paper", "uint8", 1),
            "hog_templates": lambda: _core.templates(F, s.Params(features="hog").compiled, "auto", 1),
            "match_matrix": lambda: s.match_matrix(M, r_window=999, progress=False),
            "normalise_queries": lambda: _core.normalise_queries(M, 999, 1e-6, "auto", 2),
            "match_matrix_q_window": lambda: s.match_matrix(M, q_window=999, progress=False),
        }
        for name, call in calls.items():
            sigint_after(1.0)
            try:
                call()
                print(name, "finished")
            except KeyboardInterrupt:
                print(name, f"{time.perf_counter() - sent[-1]:.3f}")
    """, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stdout.splitlines()
    assert len(lines) == 7, proc.stdout
    for line in lines:
        name, latency = line.split()
        assert latency != "finished", f"{name} finished before the signal: make it longer"
        assert float(latency) < 0.5, line


def test_parameters_that_would_hang_or_give_nan_are_refused():
    with pytest.raises(ValueError, match="eps"):
        Params(eps=0.0)
    with pytest.raises(ValueError, match="r_window"):
        Params(r_window=1001)
    with pytest.raises(ValueError, match="r_window"):
        _core.normalise_neighbourhood(np.ones((5, 5), np.float32), 10**9, "paper", 1e-6, "auto", 1)
    with pytest.raises(ValueError, match="eps"):
        _core.normalise_neighbourhood(np.ones((5, 5), np.float32), 10, "paper", 0.0, "auto", 1)
    # A stopped vehicle: identical reference frames give 0, not NaN.
    out = _core.normalise_neighbourhood(np.ones((20, 5), np.float32), 10, "paper", 1e-6, "auto", 1)
    assert np.array_equal(out, np.zeros((20, 5), np.float32))


def test_values_beyond_what_sums_can_hold_are_refused():
    rng = np.random.default_rng(10)
    T = rng.random((30, 64), dtype=np.float32)
    with pytest.raises(ValueError, match="magnitude"):
        seqslam_rs.match_templates(T * np.float32(1e37), T, params=Params(template_dtype="float32"))
    with pytest.raises(ValueError, match="magnitude"):
        _core.difference_matrix(T * np.float32(1e34), T, Params(template_dtype="float32").compiled, "auto", 1)
    with pytest.raises(ValueError, match="float32's range"):
        seqslam_rs.search(np.full((30, 30), 1e300))
    with pytest.raises(ValueError, match="magnitude"):
        seqslam_rs.search(np.full((30, 30), 3e38, np.float32))


def test_localizer_refuses_what_cannot_fit_and_bad_arguments():
    rng = np.random.default_rng(11)
    frames = rng.integers(0, 256, (2000, 8, 8), dtype=np.uint8)
    p = Params(ds=100000, vmin=1.0, vmax=1.0, vstep=0.1)
    m = Map.from_frames(frames, Params(ds=5))
    big = Map(m.templates, p, m.frame_shape)
    with pytest.raises(MemoryError, match="ds"):
        Localizer(map=Map(np.repeat(big.templates, 500, axis=0), p, m.frame_shape))
    with pytest.raises(TypeError, match="params"):
        Localizer(params={"ds": 5})
    with pytest.raises(TypeError, match="map"):
        Localizer(map="x.map")
    loc = Localizer(map=m)
    with pytest.raises(ValueError, match="velocity_hints"):
        loc.extend(frames[:3], velocity_hints=[1.0])


def test_maps_that_could_not_be_loaded_are_not_made(tmp_path):
    rng = np.random.default_rng(12)
    m = Map.from_frames(rng.integers(0, 256, (6, 8, 8), dtype=np.uint8))
    with pytest.raises(ValueError, match="timestamps"):
        Map(m.templates, m.params, m.frame_shape, timestamps=np.zeros((6, 3)))
    with pytest.raises(ValueError, match="positions"):
        Map(m.templates, m.params, m.frame_shape, positions=np.zeros(6))
    with pytest.raises(ValueError, match="frame_shape"):
        Map(m.templates, m.params, (-8, -8))
    with pytest.raises(ValueError, match="at least one"):
        Map(m.templates[:0], m.params, m.frame_shape)
    with pytest.raises(TypeError, match="params"):
        Map(m.templates, None, m.frame_shape)


def test_result_files_with_foreign_dtypes_or_indices(tmp_path):
    rng = np.random.default_rng(13)
    R = rng.integers(0, 256, (30, 16, 32), dtype=np.uint8)
    good = match(R, R, ds=5).save(tmp_path / "r.npz")
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}
    p = tmp_path / "bad.npz"
    for c in ({**arrays, "reference_index": arrays["reference_index"].astype(">i8")},
              {**arrays, "score": arrays["score"].astype(np.float16)},
              {**arrays, "reference_index": np.full(30, 30, np.int64)}):
        np.savez(p, **c)
        with pytest.raises(ValueError, match="bad.npz"):
            MatchResult.load(p)


def test_thread_variable_with_non_ascii_digits(monkeypatch):
    from seqslam_rs.params import resolve_threads

    monkeypatch.setenv("SEQSLAM_RS_THREADS", "²")
    with pytest.raises(ValueError, match="SEQSLAM_RS_THREADS"):
        resolve_threads(None)


def test_cli_bounds_and_outputs_that_are_not_maps(small_map, capsys):
    t = small_map
    for extra in (["--workers", "99999999999999"], ["--size", "99999999x99999999"]):
        assert main(["match", str(t / "ref"), str(t / "ref"), "--out", str(t / "o"), "-q",
                     *extra]) == 2
    image = t / "ref" / "000.png"
    before = image.read_bytes()
    assert main(["learn", str(t / "ref"), "--out", str(image), "--overwrite", "-q"]) == 2
    assert "not a map file" in capsys.readouterr().err and image.read_bytes() == before
    assert main(["learn", str(t / "ref"), "--out", str(t / "ref"), "--overwrite", "-q"]) == 2


def test_fifos_for_result_files_are_refused_not_waited_on(tmp_path, capsys):
    # Issue 23, item 13: view and MatchResult.load hung on a FIFO result.npz or summary.json.
    import threading

    from seqslam_rs import MatchResult

    fifo = tmp_path / "result.npz"
    os.mkfifo(fifo)
    done = []
    t = threading.Thread(target=lambda: done.append(_raises(lambda: MatchResult.load(fifo))), daemon=True)
    t.start()
    t.join(5)
    assert done == ["not a seqslam_rs result file (expected a regular file)"]
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    os.mkfifo(run_dir / "summary.json")
    t = threading.Thread(target=lambda: done.append(main(["view", str(run_dir), "-q"])), daemon=True)
    t.start()
    t.join(5)
    assert done[1:] == [2] and "expected a regular file" in capsys.readouterr().err


def _raises(call):
    try:
        call()
    except ValueError as e:
        return str(e).split(": ", 1)[1]
    return "no error"


def test_result_members_are_checked_from_their_headers_before_decompressing(tmp_path):
    # Issue 23, item 12: a 2 MB result.npz took 2.1 GB before it was rejected.
    import io
    import zipfile

    from seqslam_rs import MatchResult

    rng = np.random.default_rng(0)
    ref = rng.integers(0, 256, (40, 16, 32), dtype=np.uint8)
    r = match(ref, ref, ds=4)
    good = r.save(tmp_path / "r.npz")
    assert MatchResult.load(good) == r

    def with_member(name, shape, dtype="<f4"):
        out = tmp_path / f"{name}.npz"
        with zipfile.ZipFile(good) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
            for item in src.infolist():
                dst.writestr(item, src.read(item.filename))
            header = io.BytesIO()
            np.lib.format.write_array_header_1_0(
                header, {"descr": dtype, "fortran_order": False, "shape": shape})
            dst.writestr(f"{name}.npy", header.getvalue())  # a header, and no data
        return out

    with pytest.raises(ValueError, match=r"corrupted result file \(difference: float32 \(40, 1000000000\)\)"):
        MatchResult.load(with_member("difference", (40, 10**9)))
    with pytest.raises(ValueError, match=r"arrays \[.*'junk'"):
        MatchResult.load(with_member("junk", (10**9,)))


def test_ctrl_c_does_not_wait_for_image_decodes_in_flight(tmp_path):
    # Issue 23, item 15: load_folder waited for the decodes in flight (14.9 s on a
    # 132-megapixel PNG) before the KeyboardInterrupt reached the caller.
    import cv2

    for i in range(4):
        cv2.imwrite(str(tmp_path / f"f{i}.png"), np.zeros((8, 8), np.uint8))
    proc = _child(f"""
        import seqslam_rs.io.images as images
        from seqslam_rs.io import load_folder
        slow = images._decode
        images._decode = lambda buf, p: (time.sleep(5), slow(buf, p))[1]  # a decode of 5 s
        sigint_after(0.5)
        try:
            load_folder({str(tmp_path)!r}, progress=False, n_workers=2)
            print("finished")
        except KeyboardInterrupt:
            print(f"{{time.perf_counter() - sent[0]:.3f}}")
        os._exit(0)  # the sleeping decode threads are not waited for either
    """, timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert float(proc.stdout.strip()) < 0.5, proc.stdout


@pytest.mark.parametrize("after", [0, 1])
@pytest.mark.parametrize("when", ["before", "after"])
def test_an_interrupted_overwrite_never_loses_the_output(tmp_path, monkeypatch, after, when):
    # Issue 23, item 6: SIGTERM while --overwrite committed could leave --out missing, the
    # previous run only in a hidden .out.old-*. The signal's KeyboardInterrupt is raised
    # before or just after rename number `after` (0: out moved aside, 1: the new one in).
    from seqslam_rs import files

    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("previous run")
    tmp = files.fresh_dir(tmp_path, ".out.tmp-")
    (tmp / "new.txt").write_text("this run")
    real, calls = os.rename, []

    def rename(a, b):
        calls.append((a, b))
        if len(calls) - 1 == after and when == "before":
            raise KeyboardInterrupt
        real(a, b)
        if len(calls) - 1 == after and when == "after":
            raise KeyboardInterrupt

    monkeypatch.setattr(files.os, "rename", rename)
    with pytest.raises(KeyboardInterrupt):
        files.replace_dir(tmp, out)
    monkeypatch.setattr(files.os, "rename", real)
    assert out.is_dir()
    assert {p.name for p in out.iterdir()} in ({"old.txt"}, {"new.txt"})


def test_stale_folders_of_dead_runs_are_cleaned_and_a_moved_output_restored(tmp_path):
    from seqslam_rs import files

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    out = tmp_path / "out"
    old = tmp_path / f".out.old-{dead}-abcd1234"
    old.mkdir()
    (old / "summary.json").write_text("{}")
    (tmp_path / f".out.tmp-{dead}-0123abcd").mkdir()
    (tmp_path / f".out.tmp-{os.getpid()}-0123abce").mkdir()  # ours: kept
    files.clean_stale(out)
    assert (out / "summary.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [f".out.tmp-{os.getpid()}-0123abce", "out"]


def test_two_learn_runs_cannot_both_write_one_map(tmp_path):
    # Issue 23, item 7: without --overwrite, a map written meanwhile was silently replaced.
    from seqslam_rs import Map

    frames = np.random.default_rng(0).integers(0, 256, (30, 16, 32), dtype=np.uint8)
    a, b = Map.from_frames(frames[:20]), Map.from_frames(frames[15:])
    a.save(tmp_path / "m.map", overwrite=False)
    with pytest.raises(FileExistsError):
        b.save(tmp_path / "m.map", overwrite=False)
    assert len(Map.load(tmp_path / "m.map")) == 20
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".tmp-")]
    b.save(tmp_path / "m.map")  # overwrite=True (the default) replaces it
    assert len(Map.load(tmp_path / "m.map")) == 15


def test_deeply_nested_toml_is_a_usage_error(tmp_path, capsys):
    # Issue 23 (smaller): a RecursionError before.
    (tmp_path / "deep.toml").write_text("a = " + "[" * 100_000 + "]" * 100_000 + "\n")
    assert main(["match", str(tmp_path), str(tmp_path), "--out", str(tmp_path / "o"), "--config",
                 str(tmp_path / "deep.toml"), "-q"]) == 2
    assert "nested too deeply" in capsys.readouterr().err


def test_view_of_a_damaged_summary_is_a_usage_error(tmp_path, capsys):
    # Issue 23 (smaller): a KeyError/AttributeError before.
    import json

    assert main(["demo", "--out", str(tmp_path / "o"), "--quiet"]) == 0
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    summary["inputs"] = 5
    (tmp_path / "o" / "summary.json").write_text(json.dumps(summary))
    assert main(["view", str(tmp_path / "o"), "-q"]) == 2
    assert "summary.json is damaged" in capsys.readouterr().err


def test_sizes_are_exact_and_huge_values_are_not_printed_whole():
    # Issue 23 (smaller): "9223372036854775807" was refused as above 2^63 - 1 (a float
    # rounding), and messages printed 300-digit integers.
    from seqslam_rs.memory import parse_size

    assert parse_size("9223372036854775807") == 2**63 - 1
    with pytest.raises(ValueError) as e:
        parse_size(10**300)
    assert len(str(e.value)) < 200


def test_an_unwritable_output_folder_is_refused_before_any_work(tmp_path, monkeypatch, capsys):
    # Issue 23 (smaller): it was found only after the computation. (Root may write anywhere,
    # so the permission is simulated.)
    import seqslam_rs.cli.output as output

    parent = tmp_path / "ro"
    parent.mkdir()
    real = os.access
    monkeypatch.setattr(output.os, "access", lambda p, mode: False if Path(p) == parent else real(p, mode))
    import seqslam_rs.demo as demo

    calls = []
    monkeypatch.setattr(demo, "make_demo", lambda *a, **k: calls.append(1))  # the work
    assert main(["demo", "--out", str(parent / "o"), "--quiet"]) == 2
    assert "is not writable" in capsys.readouterr().err and not calls


def test_parameter_errors_do_not_print_huge_values_whole():
    for kw in ({"ds": 10**300}, {"vmin": 10**400}, {"r_exclude": -(10**300)}):
        with pytest.raises(ValueError) as e:
            Params(**kw)
        assert len(str(e.value)) < 160, str(e.value)
